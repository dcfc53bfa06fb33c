"""Forward decay (Cormode et al., ICDE 2009) of a domain's live counts by its own half-life,
kept at write time, so a live read of a decaying domain is a look-up and one multiplication.

A read as of version V weighs a contribution applied at v by 2^(-(V - v)/H) (`reads.decay`).
That is 2^((v - B)/H) * 2^(-(V - B)/H) for any base version B: the first factor is fixed when
the contribution is written, the second is the same for every cell at V. So each cell keeps

    decayed = sum over its live contributions of delta * 2^((v - B)/H)

and a read at V multiplies it by 2^(-(V - B)/H). Writes add (or, retracting, subtract) their
scaled delta. The scale grows with v: when a write's version is more than
`REBASE_EXPONENT` half-lives past B, the domain's whole column is multiplied by
2^(-(v - B)/H) and B moves to v, in the write's transaction; so V - B stays below that
bound at every commit, and nothing overflows.

Precision: each cell also keeps `decayed_slack`, a bound on the rounding error of its
decayed count (every addition adds the unit roundoff times its result; a rebase scales it).
Sums of positive terms stay within a few units in the last place; but a retraction
subtracts, and when what it leaves is small next to what it took away (a recent
contribution retracted from a cell whose others are many half-lives older), the
cancellation leaves more error than value. So after a retraction, every cell of its keys
whose slack passes `RELATIVE_TOLERANCE` of its value is summed again from the live
contributions that touched it (`store.decay_keys` names them).
The answer then equals the ledger replayed (`history.read`) to ~1e-10 relative.
"""

from dataclasses import dataclass

import numpy as np
from sqlalchemy import Connection

from ..store import counts, decay_keys, domains, ledger
from ..store.counts import UNIT, Decayed
from ..store.delta import Delta
from .deltas import restricted, sum_deltas

#: A write more than this many half-lives past the base rebases first: stored values stay
#: below 2^256 times the counts, far from overflow, and the scale's own error (which grows
#: with its exponent) stays below 256 units in the last place.
REBASE_EXPONENT = 256.0
#: A cell whose error bound passes this fraction of its value is summed again from the ledger.
RELATIVE_TOLERANCE = 1e-10
#: Below this a decayed count is zero for every purpose (and subnormal: no relative precision).
ABSOLUTE_FLOOR = 1e-290


def scale_error(exponent: float) -> float:
    """The relative error of 2^x computed for an x that was itself rounded: |x| ulps of x
    become about 0.69 |x| ulps of 2^x, and exp2 adds a few of its own."""
    return UNIT * (4.0 + abs(exponent))


@dataclass(frozen=True)
class Scale:
    """A decaying domain's half-life and the base of its decayed column, as a write holds them."""

    half_life: float
    base: int

    def exponent(self, version: int) -> float:
        return (version - self.base) / self.half_life

    def of(self, version: int) -> float:
        """2^((v - B)/H): the weight a contribution applied at `version` is stored with."""
        return float(np.exp2(self.exponent(version)))

    def decayed(self, delta: Delta, version: int) -> Decayed:
        """A delta applied at `version`, scaled for the decayed column (its product rounds once)."""
        amount = delta.count * self.of(version)
        return Decayed(amount, np.zeros_like(amount))


def held_scale(conn: Connection, domain_id: int, version: int) -> Scale | None:
    """The scale of a write that leaves the domain at `version`, read under its `hold`
    (None: the domain does not decay); rebases first when `version` is too far past the base."""
    half_life, base = domains.decay_state(conn, domain_id)
    if half_life is None:
        return None
    if base is None:
        raise RuntimeError(f"domain {domain_id} has a half-life but no decayed counts (run migrations)")
    scale = Scale(half_life, base)
    if scale.exponent(version) > REBASE_EXPONENT:
        shift = -scale.exponent(version)
        counts.rescale_decayed(conn, domain_id, float(np.exp2(shift)), scale_error(shift))
        domains.set_decay_base(conn, domain_id, version)
        scale = Scale(half_life, version)
    return scale


def scaled_sum(
    deltas: list[Delta], versions: list[int], scale: Scale, n_actions: int
) -> tuple[Delta, Decayed]:
    """The sum of many deltas (an import's batch), undecayed and scaled, cell for cell; the
    scaled sum's slack bounds its summation error (n terms: n units of its magnitude)."""
    plain = sum_deltas(deltas, n_actions)
    scaled = sum_deltas(
        [
            Delta(d.keys, d.key_index, d.action, d.count * scale.of(v))
            for d, v in zip(deltas, versions, strict=True)
        ],
        n_actions,
    )
    if not (np.array_equal(plain.keys, scaled.keys) and np.array_equal(plain.action, scaled.action)):
        raise AssertionError("the scaled sum has other cells than the sum")  # both sum the same cells
    return plain, Decayed(scaled.count, UNIT * len(deltas) * np.abs(scaled.count))


def repair_after_retraction(conn: Connection, domain_id: int, scale: Scale, keys: list[str]) -> int:
    """Sum the decayed cells of those `keys` that cancellation left imprecise again from the
    live contributions that touched them (the retracted one already marked), in id order;
    returns how many keys were summed again."""
    imprecise = counts.imprecise_keys(conn, domain_id, keys, RELATIVE_TOLERANCE, ABSOLUTE_FLOOR)
    if not imprecise:
        return 0
    wanted = np.array(imprecise)
    touching = decay_keys.contributions(conn, domain_id, imprecise)
    live = [e for e in ledger.history(conn, domain_id) if e.retracted_version is None and e.id in touching]
    parts, terms = [], []
    for entry, delta in zip(live, ledger.deltas(conn, [entry.id for entry in live]), strict=True):
        part = restricted(delta, wanted)
        if part.n_cells:
            parts.append(Delta(part.keys, part.key_index, part.action, part.count * scale.of(entry.version)))
            terms.append(Delta(part.keys, part.key_index, part.action, np.ones(part.n_cells)))
    n_actions = int(max((int(p.action.max()) for p in parts), default=0)) + 1
    cells = sum_deltas(parts, n_actions)
    n_terms = sum_deltas(terms, n_actions).count
    counts.set_decayed(conn, domain_id, imprecise, cells, UNIT * n_terms * np.abs(cells.count))
    return len(imprecise)
