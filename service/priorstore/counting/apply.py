"""The one place a contribution changes a domain's counts: applied (submitted), retracted,
or imported (`ops.transfer`).

Each holds the domain's row (`domains.hold`, so writes to one domain queue and a delete waits
for them), adds or subtracts the delta in the counts table, moves the domain's version and
writes the ledger, in that order and in one transaction: counts and ledger never disagree.
A domain with a half-life also keeps its forward-decayed counts here, in the same statements
(`forward_decay`): every way a contribution comes or goes keeps them exact. (A domain's
half-life is set when it is created and never changes, so nothing else moves them.) Its
writes, and those of a domain a decayed look-up asked to index (`reads.key_index`), record
which keys each contribution touched (`decay_keys`).
"""

from collections.abc import Sequence
from dataclasses import dataclass, field

from sqlalchemy import Connection, Engine
from sqlalchemy.exc import IntegrityError

from .. import metrics
from ..errors import Conflict, IdempotencyKeyReused, NotFound
from ..store import counts, decay_keys, domains, ledger
from ..store.db import read_transaction, write_transaction
from ..store.delta import Delta
from ..store.idempotency import AnswerOf, Written
from ..store.models import utc_text
from . import forward_decay


@dataclass(frozen=True)
class Contribution:
    """A counted contribution waiting to be applied: its delta and what the ledger keeps of it."""

    kind: str
    delta: Delta
    weight: float
    label: str
    n_rows: int
    digest: str  # of the request that made it (`store.idempotency`)
    idempotency_key: str | None
    tags: dict[str, str] = field(default_factory=dict)


def _replay(
    conn: Connection,
    record: domains.DomainRecord,
    contribution: Contribution,
    answer: AnswerOf[ledger.ContributionSummary],
) -> bytes | None:
    """The first answer of the contribution that took this key (the contribution as it reads
    now, for one made before answers were kept), or None."""
    if contribution.idempotency_key is None:
        return None
    row = ledger.by_idempotency_key(conn, record.id, contribution.idempotency_key)
    if row is None:
        return None
    if row.request_digest != contribution.digest:
        raise IdempotencyKeyReused(
            "this Idempotency-Key was used for a different request",
            details={"idempotency_key": contribution.idempotency_key},
        )
    return row.answer if row.answer is not None else answer(ledger.contribution(row, record.name))


def apply(
    engine: Engine,
    record: domains.DomainRecord,
    contribution: Contribution,
    answer: AnswerOf[ledger.ContributionSummary],
) -> Written:
    """Add the delta, bump the version and write the ledger row (with its answer, when the
    write carries an Idempotency-Key) in one transaction; a replay of an earlier identical
    write returns that write's first answer."""
    try:
        with write_transaction(engine) as conn:
            replay = _replay(conn, record, contribution, answer)
            if replay is not None:
                return Written(replay, replayed=True)
            keys_pending = domains.hold(conn, record.id)
            version = domains.bump_version(conn, record.id)
            scale = forward_decay.held_scale(conn, record.id, version)
            decayed = None if scale is None else scale.decayed(contribution.delta, version)
            counts.add_delta(conn, record.id, contribution.delta, decayed)
            uid = ledger.new_uid()
            new = ledger.NewContribution(
                uid=uid,
                kind=contribution.kind,
                label=contribution.label,
                weight=contribution.weight,
                n_rows=contribution.n_rows,
                n_cells=contribution.delta.n_cells,
                request_digest=contribution.digest,
                delta=contribution.delta.to_bytes(),
                version=version,
                tags=contribution.tags,
                idempotency_key=contribution.idempotency_key,
            )
            ledger.add(conn, record.id, [new])
            row = ledger.by_uid(conn, record.id, uid)
            if scale is not None or keys_pending is not None:
                decay_keys.add(conn, record.id, [(row.id, contribution.delta.keys)])
            first = answer(ledger.contribution(row, record.name))
            if contribution.idempotency_key is not None:
                ledger.keep_answer(conn, row.id, first)
        metrics.CONTRIBUTIONS_APPLIED.labels(contribution.kind).inc()
        metrics.ROWS_INGESTED.inc(contribution.n_rows)
        return Written(first, replayed=False)
    except IntegrityError:
        # A concurrent write with the same key committed first: answer with its first answer.
        with read_transaction(engine) as conn:
            replay = _replay(conn, record, contribution, answer)
        if replay is None:
            raise
        return Written(replay, replayed=True)


def retract(
    engine: Engine,
    domain_name: str,
    contribution_id: int,
    idempotency_key: str | None,
    answer: AnswerOf[ledger.ContributionSummary],
) -> Written:
    """Subtract exactly what a contribution added; a second retraction is a conflict, and a
    retry with the first one's Idempotency-Key returns its first answer."""
    with write_transaction(engine) as conn:
        record = domains.find(conn, domain_name)
        domains.hold(conn, record.id)
        row = ledger.locked(conn, record.id, contribution_id)
        if row is None:
            raise NotFound(
                f"no contribution {contribution_id} in domain {domain_name!r}",
                details={"contribution": contribution_id},
            )
        if row.retracted_at is not None:
            if idempotency_key is not None and idempotency_key == row.retraction_key:
                first = row.retraction_answer  # None for a retraction made before answers were kept
                return Written(first or answer(ledger.contribution(row, record.name)), True)
            raise Conflict(
                f"contribution {contribution_id} was already retracted",
                details={"contribution": contribution_id, "retracted_at": utc_text(row.retracted_at)},
            )
        delta = Delta.from_bytes(row.delta)
        version = domains.bump_version(conn, record.id)
        scale = forward_decay.held_scale(conn, record.id, version)
        counts.remove_delta(
            conn, record.id, delta, None if scale is None else scale.decayed(delta, row.version)
        )
        updated = ledger.mark_retracted(conn, contribution_id, idempotency_key, version)
        if scale is not None:
            forward_decay.repair_after_retraction(conn, record.id, scale, delta.keys.tolist())
        first = answer(ledger.contribution(updated, record.name))
        if idempotency_key is not None:
            ledger.keep_retraction_answer(conn, contribution_id, first)
    metrics.CONTRIBUTIONS_RETRACTED.inc()
    return Written(first, replayed=False)


def apply_imported(
    conn: Connection,
    record: domains.DomainRecord,
    live: Delta,
    contributions: Sequence[ledger.NewContribution],
    version: int | None,
) -> None:
    """Add a batch of imported contributions inside the import's transaction, under the hold
    its target look-up took: the sum of their live deltas into the counts, the domain moved
    to `version` (None: the versions the export recorded, set before the first batch), and
    their ledger rows, each with the versions it was numbered. A decaying domain's decayed
    counts get each live contribution scaled by the version it was numbered."""
    if contributions and version is not None:
        domains.set_version(conn, record.id, version)
    scale = forward_decay.held_scale(conn, record.id, record.version if version is None else version)
    if scale is None:
        if live.n_cells:
            counts.add_delta(conn, record.id, live)
        if contributions:
            ledger.add(conn, record.id, contributions)
            if domains.keys_pending(conn, record.id) is not None:
                _record_keys(
                    conn, record.id, contributions, [Delta.from_bytes(new.delta) for new in contributions]
                )
        return
    deltas = [Delta.from_bytes(new.delta) for new in contributions]
    kept = [
        (new.version, delta)
        for new, delta in zip(contributions, deltas, strict=True)
        if new.retracted_at is None
    ]
    live, decayed = forward_decay.scaled_sum(
        [d for _, d in kept], [v for v, _ in kept], scale, record.n_actions
    )
    if live.n_cells:
        counts.add_delta(conn, record.id, live, decayed)
    if contributions:
        ledger.add(conn, record.id, contributions)
        _record_keys(conn, record.id, contributions, deltas)


def _record_keys(
    conn: Connection, domain_id: int, contributions: Sequence[ledger.NewContribution], deltas: Sequence[Delta]
) -> None:
    """The keys of a batch of imported contributions, just added to the ledger."""
    ids = ledger.ids_by_uid(conn, domain_id, [new.uid for new in contributions])
    decay_keys.add(
        conn,
        domain_id,
        [(ids[new.uid], delta.keys) for new, delta in zip(contributions, deltas, strict=True)],
    )
