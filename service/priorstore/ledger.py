"""The ledger: the only module that writes `contributions`. It records new entries (from
submissions and imports), retracts one exactly, and reads pages, history and deltas."""

import uuid
from collections.abc import Sequence
from dataclasses import dataclass, fields
from datetime import datetime
from typing import Any

from sqlalchemy import Connection, Engine, insert, select, update

from . import counts_sql, domains, metrics
from .db import read_transaction, write_transaction
from .deltas import Delta
from .errors import Conflict, NotFound
from .models import contributions_table, utcnow
from .schemas import ContributionList, ContributionOut, utc_text

IMPORTED_DIGEST = "imported"  # contributions brought in by an import have no request of their own


@dataclass(frozen=True)
class NewEntry:
    """A ledger row to write: a submission's (created now) or an imported one's (with the
    times and retraction it had in its store)."""

    uid: str
    kind: str
    label: str
    weight: float
    n_rows: int
    n_cells: int
    request_digest: str
    delta: bytes
    version: int
    tags: dict[str, str]
    idempotency_key: str | None = None
    created_at: datetime | None = None  # None: now
    retracted_at: datetime | None = None
    retracted_version: int | None = None


def new_uid() -> str:
    """A contribution's identity across stores (what an import matches on)."""
    return uuid.uuid4().hex


def record(conn: Connection, domain_id: int, entries: Sequence[NewEntry]) -> None:
    """Write new ledger rows, the one place contributions are inserted. The counts and the
    domain's version are the caller's to change, in the same transaction."""
    now = utcnow()
    rows = [
        {
            **{f.name: getattr(entry, f.name) for f in fields(NewEntry)},
            "domain_id": domain_id,
            "created_at": entry.created_at or now,
        }
        for entry in entries
    ]
    if rows:
        conn.execute(insert(contributions_table), rows)


def contribution(row: Any, domain_name: str) -> ContributionOut:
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


_SUMMARY = [c for c in contributions_table.c if c.name != "delta"]


def by_uid(conn: Connection, domain_id: int, uid: str) -> Any:
    """A contribution's summary row (no delta)."""
    return conn.execute(
        select(*_SUMMARY).where(
            contributions_table.c.domain_id == domain_id, contributions_table.c.uid == uid
        )
    ).one()


def by_idempotency_key(conn: Connection, domain_id: int, key: str) -> Any:
    """The contribution an Idempotency-Key made, with its request digest, or None."""
    return conn.execute(
        select(*_SUMMARY, contributions_table.c.request_digest).where(
            contributions_table.c.domain_id == domain_id, contributions_table.c.idempotency_key == key
        )
    ).first()


def retract(
    engine: Engine, domain_name: str, contribution_id: int, idempotency_key: str | None
) -> tuple[ContributionOut, bool]:
    """Subtract exactly what a contribution added; a second retraction is a conflict."""
    with write_transaction(engine) as conn:
        record = domains.find(conn, domain_name)
        domains.hold(conn, record.id)
        row = conn.execute(
            select(contributions_table)
            .where(contributions_table.c.id == contribution_id, contributions_table.c.domain_id == record.id)
            .with_for_update()
        ).first()
        if row is None:
            raise NotFound(
                f"no contribution {contribution_id} in domain {domain_name!r}",
                details={"contribution": contribution_id},
            )
        if row.retracted_at is not None:
            if idempotency_key is not None and idempotency_key == row.retraction_key:
                return contribution(row, record.name), True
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
            update(contributions_table)
            .where(contributions_table.c.id == contribution_id)
            .values(retracted_at=utcnow(), retraction_key=idempotency_key, retracted_version=version)
        )
        updated = conn.execute(select(*_SUMMARY).where(contributions_table.c.id == contribution_id)).one()
    metrics.CONTRIBUTIONS_RETRACTED.inc()
    return contribution(updated, record.name), False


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
        query = select(*_SUMMARY).where(contributions_table.c.domain_id == record.id)
        if after is not None:
            query = query.where(contributions_table.c.id > after)
        for key, value in tags:
            query = query.where(contributions_table.c.tags[key].as_string() == value)
        rows = conn.execute(query.order_by(contributions_table.c.id).limit(limit + 1)).all()
    page = [contribution(row, record.name) for row in rows[:limit]]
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
            contributions_table.c.id,
            contributions_table.c.version,
            contributions_table.c.retracted_version,
            contributions_table.c.tags,
        )
        .where(contributions_table.c.domain_id == domain_id)
        .order_by(contributions_table.c.id)
    ).all()
    return [Entry(row.id, row.version, row.retracted_version, row.tags or {}) for row in rows]


def deltas(conn: Connection, contribution_ids: Sequence[int]) -> list[Delta]:
    """The deltas of these contributions in id order: sums over them are then reproducible to
    the last bit."""
    found: list[Delta] = []
    ids = sorted(contribution_ids)
    for start in range(0, len(ids), 10_000):  # under every driver's parameter limit
        blobs = conn.execute(
            select(contributions_table.c.delta)
            .where(contributions_table.c.id.in_(ids[start : start + 10_000]))
            .order_by(contributions_table.c.id)
        ).scalars()
        found.extend(Delta.from_bytes(blob) for blob in blobs)
    return found


def live_deltas(conn: Connection, domain_id: int) -> list[Delta]:
    """The deltas of every contribution that is not retracted."""
    blobs = conn.execute(
        select(contributions_table.c.delta).where(
            contributions_table.c.domain_id == domain_id, contributions_table.c.retracted_at.is_(None)
        )
    ).scalars()
    return [Delta.from_bytes(blob) for blob in blobs]
