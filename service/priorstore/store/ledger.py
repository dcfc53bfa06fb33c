"""The ledger: the only module that reads or writes the `contributions` table. It records new
contributions (submitted or imported), marks one retracted, and reads pages, history and
deltas; the transactions are its callers'."""

import uuid
from collections.abc import Collection, Sequence
from dataclasses import dataclass, fields
from datetime import datetime
from typing import Any

import numpy as np
import orjson
from sqlalchemy import Connection, Text, cast, delete, func, insert, select, union, update

from .delta import Delta
from .models import contributions_table, utcnow

IMPORTED_DIGEST = "imported"  # contributions brought in by an import have no request of their own


@dataclass(frozen=True)
class NewContribution:
    """A ledger row to write: a submitted contribution's (created now) or an imported one's (with the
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


def add(conn: Connection, domain_id: int, contributions: Sequence[NewContribution]) -> None:
    """Write new ledger rows, the one place contributions are inserted. The counts and the
    domain's version are the caller's to change, in the same transaction."""
    now = utcnow()
    rows = [
        {
            **{f.name: getattr(new, f.name) for f in fields(NewContribution)},
            "domain_id": domain_id,
            "created_at": new.created_at or now,
        }
        for new in contributions
    ]
    if rows:
        conn.execute(insert(contributions_table), rows)


@dataclass(frozen=True)
class ContributionSummary:
    """A contribution without its delta: what a write answers and a page of the ledger lists."""

    id: int
    domain: str
    kind: str
    label: str
    weight: float
    n_rows: int
    n_cells: int
    version: int
    created_at: datetime
    retracted_at: datetime | None
    retracted_version: int | None
    tags: dict[str, str]


@dataclass(frozen=True)
class ContributionPage:
    contributions: list[ContributionSummary]
    next_after: int | None  # the id to page on from; None on the last page


def contribution(row: Any, domain_name: str) -> ContributionSummary:
    return ContributionSummary(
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


_SUMMARY = [c for c in contributions_table.c if c.name not in ("delta", "answer", "retraction_answer")]


def by_uid(conn: Connection, domain_id: int, uid: str) -> Any:
    """A contribution's summary row (no delta)."""
    return conn.execute(
        select(*_SUMMARY).where(
            contributions_table.c.domain_id == domain_id, contributions_table.c.uid == uid
        )
    ).one()


def by_idempotency_key(conn: Connection, domain_id: int, key: str) -> Any:
    """The contribution an Idempotency-Key made, with its request digest and first answer, or None."""
    return conn.execute(
        select(*_SUMMARY, contributions_table.c.answer).where(
            contributions_table.c.domain_id == domain_id, contributions_table.c.idempotency_key == key
        )
    ).first()


def locked(conn: Connection, domain_id: int, contribution_id: int) -> Any:
    """A contribution of the domain, delta included, locked for a retraction; or None."""
    return conn.execute(
        select(contributions_table)
        .where(contributions_table.c.id == contribution_id, contributions_table.c.domain_id == domain_id)
        .with_for_update()
    ).first()


def mark_retracted(conn: Connection, contribution_id: int, retraction_key: str | None, version: int) -> Any:
    """Mark a contribution retracted at `version` (its counts are the caller's to subtract);
    returns its summary row."""
    conn.execute(
        update(contributions_table)
        .where(contributions_table.c.id == contribution_id)
        .values(retracted_at=utcnow(), retraction_key=retraction_key, retracted_version=version)
    )
    return conn.execute(select(*_SUMMARY).where(contributions_table.c.id == contribution_id)).one()


def keep_answer(conn: Connection, contribution_id: int, answer: bytes) -> None:
    """Keep the body a contribution with an Idempotency-Key answered, for its replays."""
    conn.execute(
        update(contributions_table).where(contributions_table.c.id == contribution_id).values(answer=answer)
    )


def keep_retraction_answer(conn: Connection, contribution_id: int, answer: bytes) -> None:
    """Keep the body a retraction with an Idempotency-Key answered, for its replays."""
    conn.execute(
        update(contributions_table)
        .where(contributions_table.c.id == contribution_id)
        .values(retraction_answer=answer)
    )


def page(
    conn: Connection, domain_id: int, after: int | None, limit: int, tags: Sequence[tuple[str, str]] = ()
) -> list[Any]:
    """Up to `limit` summary rows in the order they were applied, after the id `after`; with
    `tags`, only those carrying every one of them."""
    query = select(*_SUMMARY).where(contributions_table.c.domain_id == domain_id)
    if after is not None:
        query = query.where(contributions_table.c.id > after)
    for key, value in tags:
        query = query.where(contributions_table.c.tags[key].as_string() == value)
    return list(conn.execute(query.order_by(contributions_table.c.id).limit(limit)).all())


def n_live(conn: Connection, domain_id: int) -> int:
    """How many contributions of the domain are not retracted."""
    return int(
        conn.execute(
            select(func.count())
            .select_from(contributions_table)
            .where(contributions_table.c.domain_id == domain_id, contributions_table.c.retracted_at.is_(None))
        ).scalar_one()
    )


def last_write(conn: Connection, domain_id: int) -> datetime | None:
    """When the domain's ledger last changed: its newest contribution or retraction."""
    mine = contributions_table.c.domain_id == domain_id
    # One aggregate a statement: each is then one probe of its index (revision 0012); two in
    # one SELECT scanned the ledger.
    created, retracted = (
        conn.execute(select(func.max(column)).where(mine)).scalar()
        for column in (contributions_table.c.created_at, contributions_table.c.retracted_at)
    )
    times = [t for t in (created, retracted) if t is not None]
    return max(times) if times else None


def present_uids(conn: Connection, domain_id: int, uids: Sequence[str]) -> set[str]:
    """Which of these uids the domain's ledger holds already (what an import skips)."""
    return set(
        conn.execute(
            select(contributions_table.c.uid).where(
                contributions_table.c.domain_id == domain_id, contributions_table.c.uid.in_(uids)
            )
        ).scalars()
    )


def ids_by_uid(conn: Connection, domain_id: int, uids: Sequence[str]) -> dict[str, int]:
    """The ids of these contributions, by uid (an import's batch, just added)."""
    c = contributions_table.c
    found: dict[str, int] = {}
    for start in range(0, len(uids), 10_000):
        part = list(uids[start : start + 10_000])
        rows = conn.execute(select(c.uid, c.id).where(c.domain_id == domain_id, c.uid.in_(part)))
        found.update((uid, contribution_id) for uid, contribution_id in rows)
    return found


def unknown_ids(cursor: Any, sqlite: bool, domain_id: int, ids: Collection[int]) -> list[int]:
    """Which of these contribution ids the domain does not have, on a DBAPI cursor (the
    revalidation of a filtered snapshot checks them before it may answer 304)."""
    if not ids:
        return []
    mark = "?" if sqlite else "%s"
    marks = ", ".join([mark] * len(ids))
    cursor.execute(
        f"SELECT id FROM contributions WHERE domain_id = {mark} AND id IN ({marks})", (domain_id, *ids)
    )
    return sorted(set(ids) - {row[0] for row in cursor.fetchall()})


def full_rows(conn: Connection, domain_id: int) -> list[Any]:
    """Every contribution of a domain with its delta, in the order it was applied (exports)."""
    return list(
        conn.execute(
            select(contributions_table)
            .where(contributions_table.c.domain_id == domain_id)
            .order_by(contributions_table.c.id)
        ).all()
    )


def versions(conn: Connection, domain_id: int) -> dict[str, tuple[int, int | None]]:
    """Each contribution's uid with the versions it was applied and retracted at (imports)."""
    rows = conn.execute(
        select(
            contributions_table.c.uid, contributions_table.c.version, contributions_table.c.retracted_version
        ).where(contributions_table.c.domain_id == domain_id)
    )
    return {row.uid: (row.version, row.retracted_version) for row in rows}


def forget_domain(conn: Connection, domain_id: int) -> None:
    """Delete a domain's ledger (`domains.remove`, under its lock)."""
    conn.execute(delete(contributions_table).where(contributions_table.c.domain_id == domain_id))


@dataclass(frozen=True)
class ContributionVersions:
    """What replaying the ledger needs of a contribution: when it counted, and its tags."""

    id: int
    version: int
    retracted_version: int | None
    tags: dict[str, str]
    n_cells: int = 0  # its delta's cells (`changes` reads them; `history` does not)

    def live_at(self, version: int) -> bool:
        """Applied at or before `version`, and not retracted at or before it."""
        return self.version <= version and (
            self.retracted_version is None or self.retracted_version > version
        )


def history(conn: Connection, domain_id: int) -> list[ContributionVersions]:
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
    return [ContributionVersions(row.id, row.version, row.retracted_version, row.tags or {}) for row in rows]


def changes(conn: Connection, domain_id: int, since: int, until: int) -> list[ContributionVersions]:
    """The contributions applied or retracted after `since` and at or before `until` (tags
    left out, sizes in): what replaying from one version to another needs, not the whole ledger."""
    c = contributions_table.c
    # A union of two range reads, each on its index (revision 0012): the OR of the two ranges
    # in one WHERE scanned the ledger.
    applied, retracted = (
        select(c.id, c.version, c.retracted_version, c.n_cells).where(
            c.domain_id == domain_id, column > since, column <= until
        )
        for column in (c.version, c.retracted_version)
    )
    rows = conn.execute(union(applied, retracted).order_by("id")).all()
    return [ContributionVersions(row.id, row.version, row.retracted_version, {}, row.n_cells) for row in rows]


@dataclass(frozen=True)
class Step:
    """What one version did to the counts: a contribution's delta added (+1) or taken away (-1)."""

    version: int
    contribution_id: int
    sign: int


def steps(
    cursor: Any, sqlite: bool, domain_id: int, since: int, until: int, most_cells: int
) -> list[Step] | None:
    """On a DBAPI cursor (the look-up's own read): the writes from right after `since` to
    right after `until`, in version order, when each of those versions is one submission or
    one retraction, which `counting.apply` adds to the counts one at a time; None when one is
    not (an import adds its batches summed) or their deltas pass `most_cells` cells in all."""
    if until - since > most_cells:  # every write has a cell at least
        return None
    mark = "?" if sqlite else "%s"
    columns = "SELECT id, version, retracted_version, n_cells, request_digest FROM contributions"
    ranges = (
        f"{columns} WHERE domain_id = {mark} AND {c} > {mark} AND {c} <= {mark}"
        for c in ("version", "retracted_version")
    )
    cursor.execute(" UNION ".join(ranges), (domain_id, since, until) * 2)
    rows = cursor.fetchall()
    if sum(row[3] for row in rows) > most_cells or any(row[4] == IMPORTED_DIGEST for row in rows):
        return None
    found = [Step(version, id_, 1) for id_, version, *_ in rows if since < version <= until]
    found += [Step(gone, id_, -1) for id_, _, gone, *_ in rows if gone is not None and since < gone <= until]
    found.sort(key=lambda step: step.version)
    return found if [step.version for step in found] == list(range(since + 1, until + 1)) else None


def deltas_on(cursor: Any, sqlite: bool, contribution_ids: Sequence[int]) -> dict[int, Delta]:
    """The deltas of these contributions by id, on a DBAPI cursor (at most a few thousand ids)."""
    if not contribution_ids:
        return {}
    mark = "?" if sqlite else "%s"
    marks = ", ".join([mark] * len(contribution_ids))
    cursor.execute(f"SELECT id, delta FROM contributions WHERE id IN ({marks})", tuple(contribution_ids))
    return {int(id_): Delta.from_bytes(bytes(blob)) for id_, blob in cursor.fetchall()}


def live_tags(conn: Connection, domain_id: int, version: int) -> list[tuple[int, dict[str, str]]]:
    """Each contribution live right after `version`, with its tags, in id order. The tags
    come as text and are parsed by orjson: the JSON type's own parsing was most of the time."""
    c = contributions_table.c
    rows = conn.execute(
        select(c.id, cast(c.tags, Text))
        .where(
            c.domain_id == domain_id,
            c.version <= version,
            c.retracted_version.is_(None) | (c.retracted_version > version),
        )
        .order_by(c.id)
    ).all()
    return [(row[0], orjson.loads(row[1]) if row[1] and row[1] != "{}" else {}) for row in rows]


def present_ids(conn: Connection, domain_id: int, contribution_ids: Sequence[int]) -> set[int]:
    """Which of these contribution ids the domain's ledger holds."""
    c = contributions_table.c
    found: set[int] = set()
    ids = sorted(contribution_ids)
    for start in range(0, len(ids), 10_000):
        found.update(
            conn.execute(
                select(c.id).where(c.domain_id == domain_id, c.id.in_(ids[start : start + 10_000]))
            ).scalars()
        )
    return found


def timeline(conn: Connection, domain_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every contribution's id, version and retraction version (0: not retracted), in the
    order they were applied: a domain's history in three arrays from one scan, without the
    tags `history` decodes (the dashboard's plots, counts and catch-up read it per version)."""
    rows = conn.execute(
        select(
            contributions_table.c.id,
            contributions_table.c.version,
            func.coalesce(contributions_table.c.retracted_version, 0),
        )
        .where(contributions_table.c.domain_id == domain_id)
        .order_by(contributions_table.c.id)
    )
    # Plain tuples: numpy probes a Row for array attributes, at 5 us a row.
    table = np.array([tuple(row) for row in rows], dtype=np.int64).reshape(-1, 3)
    return table[:, 0], table[:, 1], table[:, 2]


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


def last_id(conn: Connection, domain_id: int) -> int:
    """The domain's newest contribution id; 0 when it has none."""
    newest = conn.execute(
        select(func.max(contributions_table.c.id)).where(contributions_table.c.domain_id == domain_id)
    ).scalar()
    return int(newest or 0)


def stored_deltas_down_from(
    conn: Connection, domain_id: int, newest: int, limit: int, most_cells: int
) -> list[tuple[int, bytes]]:
    """(id, stored delta) of the domain's contributions with ids up to `newest`, newest first,
    retracted ones too (`reads.key_index` walks the ledger back): at most `limit` of them and
    `most_cells` cells in all, one at least. Their sizes are read first, so a batch of large
    deltas is never fetched whole."""
    c = contributions_table.c
    sizes = conn.execute(
        select(c.id, c.n_cells)
        .where(c.domain_id == domain_id, c.id <= newest)
        .order_by(c.id.desc())
        .limit(limit)
    ).all()
    wanted: list[int] = []
    cells = 0
    for contribution_id, n_cells in sizes:
        if wanted and cells + n_cells > most_cells:
            break
        wanted.append(int(contribution_id))
        cells += n_cells
    if not wanted:
        return []
    rows = conn.execute(select(c.id, c.delta).where(c.id.in_(wanted)).order_by(c.id.desc()))
    return [(int(row.id), row.delta) for row in rows]


def live_deltas(conn: Connection, domain_id: int) -> list[Delta]:
    """The deltas of every contribution that is not retracted."""
    blobs = conn.execute(
        select(contributions_table.c.delta).where(
            contributions_table.c.domain_id == domain_id, contributions_table.c.retracted_at.is_(None)
        )
    ).scalars()
    return [Delta.from_bytes(blob) for blob in blobs]
