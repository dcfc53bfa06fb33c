"""Contributions: apply one whole or not at all, record its delta, and retract it exactly."""

import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import Connection, Engine, insert, select, update
from sqlalchemy.exc import IntegrityError

from . import counts_sql, domains, metrics
from .db import read_transaction, write_transaction
from .deltas import Delta
from .errors import Conflict, IdempotencyKeyReused, NotFound
from .models import contributions, utcnow
from .schemas import ContributionList, ContributionOut, utc_text

IMPORTED_DIGEST = "imported"  # contributions brought in by an import have no request of their own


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


def _out(row: Any, domain_name: str) -> ContributionOut:
    return ContributionOut(
        id=row.id,
        domain=domain_name,
        kind=row.kind,
        label=row.label,
        weight=row.weight,
        n_rows=row.n_rows,
        n_cells=row.n_cells,
        version=row.version,
        created_at=row.created_at,
        retracted_at=row.retracted_at,
        retracted_version=row.retracted_version,
        tags=row.tags or {},
    )


_SUMMARY = [c for c in contributions.c if c.name != "delta"]


def _by_key(conn: Connection, domain_id: int, key: str):
    return conn.execute(
        select(*_SUMMARY, contributions.c.request_digest).where(
            contributions.c.domain_id == domain_id, contributions.c.idempotency_key == key
        )
    ).first()


def _replay(conn: Connection, record: domains.DomainRecord, submission: Submission):
    if submission.idempotency_key is None:
        return None
    row = _by_key(conn, record.id, submission.idempotency_key)
    if row is not None and row.request_digest != submission.digest:
        raise IdempotencyKeyReused(
            "this Idempotency-Key was used for a different request",
            details={"idempotency_key": submission.idempotency_key},
        )
    return row


def apply(
    engine: Engine, record: domains.DomainRecord, submission: Submission
) -> tuple[ContributionOut, bool]:
    """Add the delta, bump the version and write the ledger row in one transaction.

    Returns the contribution and whether it is a replay of an earlier identical write.
    """
    try:
        with write_transaction(engine) as conn:
            replay = _replay(conn, record, submission)
            if replay is not None:
                return _out(replay, record.name), True
            domains.hold(conn, record.id)
            counts_sql.add_delta(conn, record.id, submission.delta)
            version = domains.bump_version(conn, record.id)
            contribution_id = conn.execute(
                insert(contributions)
                .values(
                    uid=uuid.uuid4().hex,
                    domain_id=record.id,
                    kind=submission.kind,
                    label=submission.label,
                    weight=submission.weight,
                    n_rows=submission.n_rows,
                    n_cells=submission.delta.n_cells,
                    idempotency_key=submission.idempotency_key,
                    request_digest=submission.digest,
                    delta=submission.delta.to_bytes(),
                    version=version,
                    tags=submission.tags,
                )
                .returning(contributions.c.id)
            ).scalar_one()
            row = conn.execute(select(*_SUMMARY).where(contributions.c.id == contribution_id)).one()
        metrics.CONTRIBUTIONS_APPLIED.labels(submission.kind).inc()
        metrics.ROWS_INGESTED.inc(submission.n_rows)
        return _out(row, record.name), False
    except IntegrityError:
        # A concurrent write with the same key committed first: answer with its result.
        with read_transaction(engine) as conn:
            replay = _replay(conn, record, submission)
        if replay is None:
            raise
        return _out(replay, record.name), True


def retract(
    engine: Engine, domain_name: str, contribution_id: int, idempotency_key: str | None
) -> tuple[ContributionOut, bool]:
    """Subtract exactly what a contribution added; a second retraction is a conflict."""
    with write_transaction(engine) as conn:
        record = domains.find(conn, domain_name)
        domains.hold(conn, record.id)
        row = conn.execute(
            select(contributions)
            .where(contributions.c.id == contribution_id, contributions.c.domain_id == record.id)
            .with_for_update()
        ).first()
        if row is None:
            raise NotFound(
                f"no contribution {contribution_id} in domain {domain_name!r}",
                details={"contribution": contribution_id},
            )
        if row.retracted_at is not None:
            if idempotency_key is not None and idempotency_key == row.retraction_key:
                return _out(row, record.name), True
            raise Conflict(
                f"contribution {contribution_id} was already retracted",
                details={
                    "contribution": contribution_id,
                    "retracted_at": utc_text(row.retracted_at),
                },
            )
        counts_sql.remove_delta(conn, record.id, Delta.from_bytes(row.delta))
        version = domains.bump_version(conn, record.id)
        conn.execute(
            update(contributions)
            .where(contributions.c.id == contribution_id)
            .values(retracted_at=utcnow(), retraction_key=idempotency_key, retracted_version=version)
        )
        updated = conn.execute(select(*_SUMMARY).where(contributions.c.id == contribution_id)).one()
    metrics.CONTRIBUTIONS_RETRACTED.inc()
    return _out(updated, record.name), False


def list_page(
    engine: Engine,
    domain_name: str,
    after: int | None,
    limit: int,
    tags: Sequence[tuple[str, str]] = (),
) -> ContributionList:
    """Contributions in the order they were applied, a page at a time; with `tags`, only
    those carrying every one of them."""
    with read_transaction(engine) as conn:
        record = domains.find(conn, domain_name)
        query = select(*_SUMMARY).where(contributions.c.domain_id == record.id)
        if after is not None:
            query = query.where(contributions.c.id > after)
        for key, value in tags:
            query = query.where(contributions.c.tags[key].as_string() == value)
        rows = conn.execute(query.order_by(contributions.c.id).limit(limit + 1)).all()
    page = [_out(row, record.name) for row in rows[:limit]]
    return ContributionList(contributions=page, next_after=page[-1].id if len(rows) > limit else None)


@dataclass(frozen=True)
class Entry:
    """What replaying the ledger needs of a contribution: when it counted, and its tags."""

    id: int
    version: int
    retracted_version: int | None
    tags: dict[str, str]

    def live_at(self, version: int) -> bool:
        """Applied at or before `version`, and not retracted at or before it."""
        return self.version <= version and (
            self.retracted_version is None or self.retracted_version > version
        )


def history(conn: Connection, domain_id: int) -> list[Entry]:
    """Every contribution of a domain, without its delta, in the order it was applied."""
    rows = conn.execute(
        select(
            contributions.c.id,
            contributions.c.version,
            contributions.c.retracted_version,
            contributions.c.tags,
        )
        .where(contributions.c.domain_id == domain_id)
        .order_by(contributions.c.id)
    ).all()
    return [Entry(row.id, row.version, row.retracted_version, row.tags or {}) for row in rows]


def deltas(conn: Connection, contribution_ids: Sequence[int]) -> list[Delta]:
    """The deltas of these contributions in id order: sums over them are then reproducible to
    the last bit."""
    found: list[Delta] = []
    ids = sorted(contribution_ids)
    for start in range(0, len(ids), 10_000):  # under every driver's parameter limit
        blobs = conn.execute(
            select(contributions.c.delta)
            .where(contributions.c.id.in_(ids[start : start + 10_000]))
            .order_by(contributions.c.id)
        ).scalars()
        found.extend(Delta.from_bytes(blob) for blob in blobs)
    return found


def live_deltas(conn: Connection, domain_id: int) -> list[Delta]:
    """The deltas of every contribution that is not retracted."""
    blobs = conn.execute(
        select(contributions.c.delta).where(
            contributions.c.domain_id == domain_id, contributions.c.retracted_at.is_(None)
        )
    ).scalars()
    return [Delta.from_bytes(blob) for blob in blobs]
