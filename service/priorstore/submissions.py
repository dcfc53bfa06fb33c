"""From a request body to an applied contribution: parse, count in numpy, apply once."""

from dataclasses import dataclass, field

from sqlalchemy import Connection, Engine
from sqlalchemy.exc import IntegrityError

from . import counts_sql, domains, ledger, metrics, payloads
from .answers import Written, contribution_answer
from .db import read_transaction, write_transaction
from .deltas import Delta, q_function_delta, trajectory_delta
from .digest import request_digest
from .errors import IdempotencyKeyReused, InvalidInput
from .payloads import NPZ_MEDIA_TYPE, Limits


@dataclass(frozen=True)
class Submission:
    """A computed contribution waiting to be applied."""

    kind: str
    delta: Delta
    weight: float
    label: str
    n_rows: int
    digest: str
    idempotency_key: str | None
    tags: dict[str, str] = field(default_factory=dict)


def submit_q_function(
    engine: Engine,
    domain_name: str,
    body: bytes,
    media_type: str,
    weight: float,
    label: str,
    limits: Limits,
    idempotency_key: str | None,
    tags: dict[str, str] | None = None,
) -> Written:
    """Count the argmax action of each row; JSON carries weight, label and tags, npz the query
    string (`tags` here)."""
    record = domains.load(engine, domain_name)
    if media_type == NPZ_MEDIA_TYPE:
        rows = payloads.q_function_from_npz(body, weight, label, record.n_actions, limits)
    elif tags:
        raise InvalidInput("a JSON body carries its tags in the body, not in the query string")
    else:
        rows = payloads.q_function_from_json(body, record.n_actions, limits)
    delta = q_function_delta(rows.keys, rows.obs_index, rows.q, rows.weight, record.tie_policy)
    query_tags = [repr(sorted(tags.items()))] if tags else []  # unchanged digests without tags
    submission = Submission(
        kind="q_function",
        delta=delta,
        weight=rows.weight,
        label=rows.label,
        n_rows=int(rows.q.shape[0]),
        digest=request_digest("q_function", media_type, body, repr(weight), label, *query_tags),
        idempotency_key=idempotency_key,
        tags=rows.tags if media_type != NPZ_MEDIA_TYPE else tags or {},
    )
    return apply(engine, record, submission)


def submit_trajectories(
    engine: Engine, domain_name: str, body: bytes, limits: Limits, idempotency_key: str | None
) -> Written:
    """Count (observation, action) pairs by presence per trajectory, or by visits."""
    record = domains.load(engine, domain_name)
    steps = payloads.trajectories_from_json(body, record.actions, limits)
    delta = trajectory_delta(
        steps.keys,
        steps.trajectory_id,
        steps.obs_index,
        steps.action,
        steps.weight,
        steps.mode,
        record.n_actions,
    )
    submission = Submission(
        kind="trajectories",
        delta=delta,
        weight=steps.weight,
        label=steps.label,
        n_rows=int(steps.action.shape[0]),
        digest=request_digest("trajectories", body),
        idempotency_key=idempotency_key,
        tags=steps.tags,
    )
    return apply(engine, record, submission)


def _replay(conn: Connection, record: domains.DomainRecord, submission: Submission) -> bytes | None:
    """The first answer of the submission that took this key (the contribution as it reads
    now, for one made before answers were kept), or None."""
    if submission.idempotency_key is None:
        return None
    row = ledger.by_idempotency_key(conn, record.id, submission.idempotency_key)
    if row is None:
        return None
    if row.request_digest != submission.digest:
        raise IdempotencyKeyReused(
            "this Idempotency-Key was used for a different request",
            details={"idempotency_key": submission.idempotency_key},
        )
    return (
        row.answer if row.answer is not None else contribution_answer(ledger.contribution(row, record.name))
    )


def apply(engine: Engine, record: domains.DomainRecord, submission: Submission) -> Written:
    """Add the delta, bump the version and write the ledger row (with its answer, when the
    write carries an Idempotency-Key) in one transaction; a replay of an earlier identical
    write returns that write's first answer."""
    try:
        with write_transaction(engine) as conn:
            replay = _replay(conn, record, submission)
            if replay is not None:
                return Written(replay, replayed=True)
            domains.hold(conn, record.id)
            counts_sql.add_delta(conn, record.id, submission.delta)
            version = domains.bump_version(conn, record.id)
            uid = ledger.new_uid()
            entry = ledger.NewEntry(
                uid=uid,
                kind=submission.kind,
                label=submission.label,
                weight=submission.weight,
                n_rows=submission.n_rows,
                n_cells=submission.delta.n_cells,
                request_digest=submission.digest,
                delta=submission.delta.to_bytes(),
                version=version,
                tags=submission.tags,
                idempotency_key=submission.idempotency_key,
            )
            ledger.record(conn, record.id, [entry])
            row = ledger.by_uid(conn, record.id, uid)
            answer = contribution_answer(ledger.contribution(row, record.name))
            if submission.idempotency_key is not None:
                ledger.keep_answer(conn, row.id, answer)
        metrics.CONTRIBUTIONS_APPLIED.labels(submission.kind).inc()
        metrics.ROWS_INGESTED.inc(submission.n_rows)
        return Written(answer, replayed=False)
    except IntegrityError:
        # A concurrent write with the same key committed first: answer with its first answer.
        with read_transaction(engine) as conn:
            replay = _replay(conn, record, submission)
        if replay is None:
            raise
        return Written(replay, replayed=True)
