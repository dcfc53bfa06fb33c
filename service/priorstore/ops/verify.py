"""The invariant every reliability test leans on: counts equal the sum of live contributions.

A decaying domain's forward-decayed counts, read as of its version, must equal its live
contributions weighted by their age in versions, summed again from the ledger.

Checkpoints are held to the same standard: each must equal the ledger replayed, from
nothing, up to its version. They are derived data, so `repair_checkpoints` can rebuild
them; the counts are not rebuilt here (a mismatch there needs a person to look).
"""

from dataclasses import dataclass

import numpy as np
from sqlalchemy import Connection, Engine

from ..counting.deltas import sum_deltas
from ..reads import decay, history
from ..store import checkpoints, counts, domains, ledger
from ..store.db import read_transaction, write_transaction

TOLERANCE = 1e-6


@dataclass(frozen=True)
class DomainCheck:
    domain: str
    ok: bool
    n_observations: int
    mismatches: list[str]

    @property
    def checkpoints_ok(self) -> bool:
        return not any(problem.startswith("checkpoint ") for problem in self.mismatches)


def _differences(
    what: str, expected_keys: list[str], expected: np.ndarray, found_keys: list[str], found: np.ndarray
) -> list[str]:
    """How `found` differs from `expected` (rows of counts per key), at most ten of each kind."""
    nonzero = np.abs(expected).max(axis=1, initial=0) > TOLERANCE
    expected_keys = [key for key, keep in zip(expected_keys, nonzero, strict=True) if keep]
    expected = expected[nonzero]
    if expected_keys != found_keys:
        missing = sorted(set(expected_keys) - set(found_keys))[:10]
        extra = sorted(set(found_keys) - set(expected_keys))[:10]
        return [f"{what}: observation keys differ: missing {missing}, unexpected {extra}"]
    scale = np.maximum(1.0, np.abs(expected))
    bad = np.flatnonzero((np.abs(found - expected) > TOLERANCE * scale).any(axis=1))
    return [f"{what}: counts of {found_keys[i]!r} differ" for i in bad[:10]]


def _checkpoint_differences(conn: Connection, record: domains.DomainRecord) -> list[str]:
    """Replays the ledger from nothing (never from a stored checkpoint) to each checkpoint."""
    stored = checkpoints.all_of(conn, record.id)
    if not stored:
        return []
    entries = ledger.history(conn, record.id)
    table, since = history.CountsTable.empty(record.n_actions), 0
    problems: list[str] = []
    for version, checkpoint in stored:
        if version > record.version:
            problems.append(f"checkpoint {version}: beyond the domain's version {record.version}")
            continue
        table = history.replay(conn, table, entries, since, version)
        since = version
        found = history.CountsTable.from_delta(checkpoint, record.n_actions)
        problems += _differences(
            f"checkpoint {version}", table.keys.tolist(), table.counts, found.keys.tolist(), found.counts
        )
    return problems


def _decayed_differences(conn: Connection, record: domains.DomainRecord) -> list[str]:
    """The decayed column against the ledger decayed by the same half-life (none to check
    for a domain without one). Both are read on the stored keys, which the counts check
    holds to the ledger's."""
    if record.half_life is None:
        return []
    _, base = domains.decay_state(conn, record.id)
    keys, stored = counts.all_counts_arrays(conn, record.id, record.n_actions, decayed=True)
    if base is None or not keys.size:
        return [] if not keys.size else ["decayed counts: the domain has a half-life but no base version"]
    found = decay.normalised(stored, record.version, base, record.half_life)
    expected, _ = history.decayed_live_table(conn, record).lookup(keys.tolist())
    wrong = np.abs(found - expected) > TOLERANCE * np.maximum(1.0, np.abs(expected))
    bad = np.flatnonzero(wrong.any(axis=1))
    return [f"decayed counts: counts of {str(keys[i])!r} differ" for i in bad[:10]]


def check_domain(engine: Engine, name: str) -> DomainCheck:
    """Recompute a domain's counts and checkpoints from its ledger and compare them."""
    with read_transaction(engine, snapshot=True) as conn:
        record = domains.find(conn, name)
        stored_keys, stored = counts.all_counts(conn, record.id, record.n_actions)
        expected = sum_deltas(ledger.live_deltas(conn, record.id), record.n_actions)
        mismatches = _checkpoint_differences(conn, record) + _decayed_differences(conn, record)
    expected_matrix = np.zeros((expected.keys.shape[0], record.n_actions))
    expected_matrix[expected.key_index, expected.action] = expected.count
    mismatches[:0] = _differences("counts", expected.keys.tolist(), expected_matrix, stored_keys, stored)
    return DomainCheck(name, not mismatches, len(stored_keys), mismatches)


def check_all(engine: Engine) -> list[DomainCheck]:
    with engine.connect() as conn:
        names = domains.names(conn)
    return [check_domain(engine, name) for name in names]


def repair_checkpoints(engine: Engine, name: str, every: int) -> None:
    """Forget a domain's checkpoints and build them again from its ledger. Its epoch is
    renewed with them: a past prior served from a bad checkpoint is never matched again by
    its old ETag, nor answered from a cache keyed by it."""
    with write_transaction(engine) as conn:
        record = domains.find(conn, name)
        domains.hold(conn, record.id)
        domains.rewrite_history(conn, record.id, importing=record.importing)
    if not record.importing:  # a cut-off import is resumed first; reads then build them
        history.build_all_checkpoints(engine, name, every)
