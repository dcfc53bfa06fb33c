"""Domains: an action set, its pseudocount and tie policy, and the version of its counts. The only
module that reads or writes the `domains` table."""

import dataclasses
import secrets
import weakref
from dataclasses import dataclass
from datetime import datetime
from types import SimpleNamespace
from typing import Any

import numpy as np
from sqlalchemy import Connection, Engine, Select, delete, insert, select, update
from sqlalchemy.exc import IntegrityError

from ..errors import Conflict, IdempotencyKeyReused, InvalidInput, NotFound
from . import checkpoints, counts, decay_keys, ledger
from .db import is_sqlite, read_transaction, write_transaction
from .idempotency import AnswerOf, Written
from .models import domains_table

#: Domain and encoder names: a word that is safe in a URL path and a file name.
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$"


MAX_NAME = 128  # the name and encoder columns are VARCHAR(128)


@dataclass(frozen=True)
class DomainSpec:
    """A domain to create, as a request or an export gives it (`_pseudocount` reads the two
    ways of giving its pseudocount)."""

    name: str
    actions: list[str]
    pseudocount: float | list[float] | None = None
    pseudocount_total: float | None = None
    tie_policy: str = "split"
    description: str = ""
    encoder: str | None = None
    half_life: float | None = None
    features: dict[str, Any] | None = None  # the layout of its keys (`reads.features`)


@dataclass(frozen=True)
class DomainRecord:
    """What the write and read paths need to know about a domain."""

    id: int
    name: str
    actions: list[str]
    pseudocount: np.ndarray  # of each action (see `_pseudocount`)
    tie_policy: str
    description: str
    encoder: str | None
    version: int
    created_at: datetime
    epoch: str  # the identity of its history (`models.Domain.epoch`): in every ETag
    importing: bool = False  # an import that keeps versions has not finished
    half_life: float | None = None  # in versions: its prior reads decay by it (`reads.decay`)
    features: dict[str, Any] | None = None  # the layout of its structured keys (`reads.features`)
    keys_pending: int | None = None  # `models.Domain.keys_pending`: how far its key index is

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    @property
    def keys_indexed(self) -> bool:
        """Whether `decay_keys` names every contribution that touched each of its keys."""
        return self.keys_pending == 0

    def check_readable(self) -> None:
        """Refuse to read a ledger that an import is still filling in (409)."""
        if self.importing:
            raise Conflict(
                f"domain {self.name!r} is being imported: its ledger is not complete yet; "
                "wait for the import to finish, or resume a cut-off one by importing the same export again",
                details={"domain": self.name, "importing": True},
            )


@dataclass(frozen=True)
class DomainSummary:
    """A domain as the store describes it: its record, and how much it holds."""

    record: DomainRecord
    n_observations: int
    n_contributions: int


@dataclass(frozen=True)
class DomainPage:
    domains: list[DomainSummary]
    next_after: str | None  # the name to page on from; None on the last page


def _record(row: Any) -> DomainRecord:
    return DomainRecord(
        id=row.id,
        name=row.name,
        actions=list(row.actions),
        pseudocount=np.asarray(row.pseudocount, dtype=np.float64),
        tie_policy=row.tie_policy,
        description=row.description,
        encoder=row.encoder,
        version=row.version,
        created_at=row.created_at,
        epoch=row.epoch,
        importing=bool(row.importing),
        half_life=row.half_life,
        features=row.features,
        keys_pending=row.keys_pending,
    )


def new_epoch() -> str:
    """A fresh identity for a domain's history."""
    return secrets.token_hex(8)


def find(conn: Connection, name: str) -> DomainRecord:
    row = conn.execute(select(domains_table).where(domains_table.c.name == name)).first()
    if row is None:
        raise NotFound(f"no domain named {name!r}", details={"domain": name})
    return _record(row)


RECORD_CACHE_SIZE = 1024
_DOMAIN_COLUMNS = (
    "id",
    "epoch",
    "version",
    "importing",
    "keys_pending",
    "created_at",
    "name",
    "actions",
    "pseudocount",
    "tie_policy",
    "description",
    "encoder",
    "half_life",
    "features",
)
_records: "weakref.WeakKeyDictionary[Engine, dict[tuple[Any, Any], DomainRecord]]" = (
    weakref.WeakKeyDictionary()
)


def current_record(engine: Engine, cursor: Any, name: str) -> DomainRecord:
    """`domains.find` on a DBAPI cursor. Only the version, the import flag and how far its
    keys are indexed ever change under one epoch, so the decoded record is cached by the
    row's identity (id, epoch) and those are taken fresh; decoding through the column types
    keeps it the same as `find`."""
    mark = "?" if is_sqlite(engine) else "%s"
    cursor.execute(f"SELECT {', '.join(_DOMAIN_COLUMNS)} FROM domains WHERE name = {mark}", (name,))
    row = cursor.fetchone()
    if row is None:
        raise NotFound(f"no domain named {name!r}", details={"domain": name})
    cache = _records.setdefault(engine, {})
    record = cache.get((row[0], row[1]))
    if record is None:
        if len(cache) >= RECORD_CACHE_SIZE:
            cache.clear()
        decoded = {}
        for column, value in zip(_DOMAIN_COLUMNS, row, strict=True):
            if column == "half_life":  # a double either DBAPI returns as a float; PostgreSQL's
                decoded[column] = value  # numeric processor would need the cursor's type code
                continue
            impl = domains_table.c[column].type.dialect_impl(engine.dialect)
            process = impl.result_processor(engine.dialect, None)
            decoded[column] = process(value) if process is not None and value is not None else value
        record = cache[(row[0], row[1])] = _record(SimpleNamespace(**decoded))
    importing, keys_pending = bool(row[3]), row[4]
    if record.version == row[2] and record.importing == importing and record.keys_pending == keys_pending:
        return record
    return dataclasses.replace(record, version=row[2], importing=importing, keys_pending=keys_pending)


def find_or_create(conn: Connection, spec: DomainSpec) -> DomainRecord:
    """The domain named in `spec`, inserted from it when the store has none (imports)."""
    exists = conn.execute(select(domains_table.c.id).where(domains_table.c.name == spec.name)).first()
    return find(conn, spec.name) if exists else insert_new(conn, spec)


def names(conn: Connection) -> list[str]:
    """Every domain's name, sorted."""
    return list(conn.execute(select(domains_table.c.name).order_by(domains_table.c.name)).scalars())


def versions(conn: Connection) -> list[tuple[str, int]]:
    """Every domain's name and current version."""
    return [
        (name, version)
        for name, version in conn.execute(select(domains_table.c.name, domains_table.c.version))
    ]


def load(engine: Engine, name: str) -> DomainRecord:
    with engine.connect() as conn:
        return find(conn, name)


def hold(conn: Connection, domain_id: int) -> int | None:
    """Lock the domain row for this write's transaction, before anything else it writes, and
    return its `keys_pending` as the lock read it (`keys_pending`: not None when its writes
    record their keys), so a write needs no second statement for it.

    PostgreSQL's FOR NO KEY UPDATE: writes to one domain queue on it (writes to different
    domains do not), and `remove` queues behind them fairly, so no count is ever written
    for a domain that is gone and no writer can starve a delete. A shared lock would let
    a stream of writers starve `remove`. SQLite serialises its writers anyway.
    """
    held = conn.execute(
        select(domains_table.c.id, domains_table.c.keys_pending)
        .where(domains_table.c.id == domain_id)
        .with_for_update(key_share=True)
    ).first()
    if held is None:
        raise NotFound("the domain was deleted while the request ran")
    return None if held.keys_pending is None else int(held.keys_pending)


def hold_if_same(conn: Connection, domain_id: int, epoch: str) -> bool:
    """`hold` the domain row if its history is still the one of `epoch` (SQLite hands a
    deleted domain's id out again, and a rewrite gives a new epoch) and no import is filling
    it in; False otherwise."""
    held = conn.execute(
        select(domains_table.c.id)
        .where(
            domains_table.c.id == domain_id,
            domains_table.c.epoch == epoch,
            domains_table.c.importing.is_(False),
        )
        .with_for_update(key_share=True)
    ).first()
    return held is not None


def rewrite_history(conn: Connection, domain_id: int, *, importing: bool) -> None:
    """Give the domain a new epoch (every ETag and cache entry of it is then never matched
    again) and forget its checkpoints, inside the caller's transaction, holding its lock."""
    conn.execute(
        update(domains_table)
        .where(domains_table.c.id == domain_id)
        .values(epoch=new_epoch(), importing=importing)
    )
    checkpoints.forget_domain(conn, domain_id)


def renew_all_epochs(conn: Connection) -> None:
    """A new epoch for every domain (a restored store: its versions may repeat ones served
    before, with other counts), one each, inside the caller's transaction."""
    for domain_id in conn.execute(select(domains_table.c.id)).scalars().all():
        conn.execute(update(domains_table).where(domains_table.c.id == domain_id).values(epoch=new_epoch()))


def finish_import(conn: Connection, domain_id: int) -> None:
    """The import that keeps versions is complete: reads may go on."""
    conn.execute(update(domains_table).where(domains_table.c.id == domain_id).values(importing=False))


def bump_version(conn: Connection, domain_id: int) -> int:
    """Advance the domain's version by one inside the caller's transaction."""
    version = conn.execute(
        update(domains_table)
        .where(domains_table.c.id == domain_id)
        .values(version=domains_table.c.version + 1)
        .returning(domains_table.c.version)
    ).scalar()
    if version is None:
        raise NotFound("the domain was deleted while the request ran")
    return int(version)


def decay_state(conn: Connection, domain_id: int) -> tuple[float | None, int | None]:
    """The domain's half-life and the base version of its forward-decayed counts, as its row
    holds them now (a writer reads them under `hold`)."""
    row = conn.execute(
        select(domains_table.c.half_life, domains_table.c.decay_base).where(domains_table.c.id == domain_id)
    ).one()
    return row.half_life, row.decay_base


def keys_pending(conn: Connection, domain_id: int) -> int | None:
    """How far back the domain's key index may lack rows, as its row holds it now (read under
    `hold`; `models.Domain.keys_pending`): None when its writes do not record their keys."""
    pending = conn.execute(
        select(domains_table.c.keys_pending).where(domains_table.c.id == domain_id)
    ).scalar()
    return None if pending is None else int(pending)


def set_keys_pending(conn: Connection, domain_id: int, pending: int) -> None:
    """Record how far back the domain's key index may still lack rows (under `hold`)."""
    conn.execute(update(domains_table).where(domains_table.c.id == domain_id).values(keys_pending=pending))


def set_decay_base(conn: Connection, domain_id: int, base: int) -> None:
    """Move the base of the forward-decayed counts (a rebase), in the transaction that rescales them."""
    conn.execute(update(domains_table).where(domains_table.c.id == domain_id).values(decay_base=base))


def describe(conn: Connection, record: DomainRecord) -> DomainSummary:
    return DomainSummary(record, counts.n_observations(conn, record.id), ledger.n_live(conn, record.id))


DEFAULT_PSEUDOCOUNT_TOTAL = 1.0


def _pseudocount(spec: DomainSpec) -> list[float]:
    """alpha0, the Dirichlet's prior mass per action, is the domain's pseudocount per action:
    `pseudocount` gives it (one number for all, or one per action), or `pseudocount_total`
    spreads a total evenly, alpha0 = pseudocount_total / |A|. The `pseudocount` column and
    every answer's `pseudocount`/`alpha0` hold this per-action list. With neither, the total
    is `DEFAULT_PSEUDOCOUNT_TOTAL`: 1 per action gave the useless actions of a large action
    set most of the prior's mass (the `claims` experiment)."""
    if spec.pseudocount_total is not None and spec.pseudocount is not None:
        raise InvalidInput("give pseudocount (per action) or pseudocount_total, not both")
    if spec.pseudocount is None:
        total = DEFAULT_PSEUDOCOUNT_TOTAL if spec.pseudocount_total is None else spec.pseudocount_total
        return [total / len(spec.actions)] * len(spec.actions)
    if isinstance(spec.pseudocount, list):
        if len(spec.pseudocount) != len(spec.actions):
            raise InvalidInput(
                "a per-action pseudocount needs one value per action",
                details={"actions": len(spec.actions), "pseudocount": len(spec.pseudocount)},
            )
        return list(spec.pseudocount)
    return [spec.pseudocount] * len(spec.actions)


def check_actions(spec: DomainSpec, max_actions: int) -> None:
    if len(spec.actions) > max_actions:
        raise InvalidInput(
            f"a domain has at most {max_actions} actions", details={"actions": len(spec.actions)}
        )
    if len(set(spec.actions)) != len(spec.actions):
        raise InvalidInput("action names must be distinct")


def set_version(conn: Connection, domain_id: int, version: int) -> None:
    """Set the version after a batch of contributions numbered in Python (imports)."""
    conn.execute(update(domains_table).where(domains_table.c.id == domain_id).values(version=version))


def insert_new(
    conn: Connection, spec: DomainSpec, idempotency_key: str | None = None, digest: str | None = None
) -> DomainRecord:
    """Insert a domain inside the caller's transaction (the name must be free)."""
    conn.execute(
        insert(domains_table).values(
            name=spec.name,
            actions=spec.actions,
            pseudocount=_pseudocount(spec),
            tie_policy=spec.tie_policy,
            description=spec.description,
            encoder=spec.encoder,
            half_life=spec.half_life,
            features=spec.features,
            decay_base=None if spec.half_life is None else 0,  # `counting.forward_decay`
            keys_pending=None if spec.half_life is None else 0,  # `decay_keys`
            version=0,
            epoch=new_epoch(),
            idempotency_key=idempotency_key,
            request_digest=digest,
        )
    )
    return find(conn, spec.name)


def create(
    engine: Engine,
    spec: DomainSpec,
    max_actions: int,
    idempotency_key: str | None,
    digest: str,
    answer: AnswerOf[DomainSummary],
) -> Written:
    """Create a domain; a replay of an earlier identical call (one `digest`) returns its first
    answer, the bytes `answer` made of the new domain."""
    check_actions(spec, max_actions)
    try:
        with write_transaction(engine) as conn:
            if idempotency_key is not None:
                replay = _replay(conn, idempotency_key, digest, answer)
                if replay is not None:
                    return Written(replay, replayed=True)
            if conn.execute(select(domains_table.c.id).where(domains_table.c.name == spec.name)).first():
                raise Conflict(f"a domain named {spec.name!r} exists", details={"domain": spec.name})
            record = insert_new(conn, spec, idempotency_key, digest)
            first = answer(describe(conn, record))
            if idempotency_key is not None:  # kept for its replays
                conn.execute(
                    update(domains_table).where(domains_table.c.id == record.id).values(answer=first)
                )
            return Written(first, replayed=False)
    except (IntegrityError, Conflict):
        # A concurrent create won the race on the name or the key. On PostgreSQL it may have
        # committed between the key's look-up and the name's: a twin of it is a replay.
        with read_transaction(engine) as conn:
            replay = _replay(conn, idempotency_key, digest, answer) if idempotency_key else None
            if replay is not None:
                return Written(replay, replayed=True)
        raise Conflict(f"a domain named {spec.name!r} exists", details={"domain": spec.name}) from None


def _replay(conn: Connection, key: str, digest: str, answer: AnswerOf[DomainSummary]) -> bytes | None:
    """The first answer of the create that took this key (the domain as it reads now, for one
    made before answers were kept), or None."""
    row = conn.execute(select(domains_table).where(domains_table.c.idempotency_key == key)).first()
    if row is None:
        return None
    if row.request_digest != digest:
        raise IdempotencyKeyReused("this Idempotency-Key was used for a different request")
    return row.answer if row.answer is not None else answer(describe(conn, _record(row)))


def list_page(engine: Engine, after: str | None, limit: int, only: str | None = None) -> DomainPage:
    """Domains by name, a page at a time (`only`: the one domain a scoped key may see)."""
    with read_transaction(engine) as conn:
        rows = conn.execute(_page_query("", after, only).limit(limit + 1)).all()
        page = [describe(conn, _record(row)) for row in rows[:limit]]
    return DomainPage(domains=page, next_after=page[-1].record.name if len(rows) > limit else None)


def _page_query(contains: str, after: str | None, only: str | None) -> Select[Any]:
    """Domains by name after `after`: those whose name contains `contains` (taken literally),
    or only the one named `only`."""
    query = select(domains_table)
    if contains:
        escaped = contains.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
        query = query.where(domains_table.c.name.ilike(f"%{escaped}%", escape="\\"))
    if after is not None:
        query = query.where(domains_table.c.name > after)
    if only is not None:
        query = query.where(domains_table.c.name == only)
    return query.order_by(domains_table.c.name)


def search_page(
    engine: Engine, contains: str, after: str | None, limit: int, only: str | None = None
) -> tuple[list[DomainRecord], str | None]:
    """`list_page` for the dashboard: names containing `contains`, without the per-domain
    counts (the caller asks for those of the page it shows)."""
    with read_transaction(engine) as conn:
        rows = conn.execute(_page_query(contains, after, only).limit(limit + 1)).all()
    page = [_record(row) for row in rows[:limit]]
    return page, page[-1].name if len(rows) > limit else None


def get(engine: Engine, name: str) -> DomainSummary:
    with read_transaction(engine) as conn:
        return describe(conn, find(conn, name))


def remove(engine: Engine, name: str) -> None:
    """Delete a domain with its counts and ledger.

    The domain row is locked first, behind the writes that `hold` it: a write either commits
    before (and its counts are deleted here) or finds the domain gone. The counts table has
    no foreign key (checking it per row cost 40% of PostgreSQL's insert rate), so these
    locks are what keep it free of orphans.
    """
    with write_transaction(engine) as conn:
        record = find(conn, name)
        conn.execute(select(domains_table.c.id).where(domains_table.c.id == record.id).with_for_update())
        counts.forget_domain(conn, record.id)
        decay_keys.forget_domain(conn, record.id)
        ledger.forget_domain(conn, record.id)
        checkpoints.forget_domain(conn, record.id)
        conn.execute(delete(domains_table).where(domains_table.c.id == record.id))
