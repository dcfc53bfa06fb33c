"""The storage half of the load model: bytes per stored observation and per ledger row, and
snapshot bytes per 1e6 observations, each at two or three sizes so their growth shows.

Two series per store, each size a domain of its own, costed by what it added to the store's
tables (so the schema's fixed pages and other domains drop out):
- observations: one Q-function of S distinct keys (S = 1e4, 1e5, 1e6 in a full run); the
  counts hold its cells and the ledger its exact delta;
- ledger length: L contributions of ROWS_EACH rows over a fixed pool of keys, loaded through
  `POST /v1/import` (one request, not L), so the counts stay the pool's size while the ledger
  grows; then one past read (as_of the last version but one) builds the checkpoints such
  reads keep.
SQLite's sizes are its pages per table and index (`dbstat`, after a WAL checkpoint);
PostgreSQL's are `pg_total_relation_size` (indexes and TOAST included).
"""

from __future__ import annotations

import itertools
import sqlite3
from dataclasses import dataclass

import httpx
import numpy as np
from sqlalchemy import create_engine, text

import harness
from actionpriors.client import PriorClient
from learner_model import ACTIONS, pool_keys
from md_table import markdown, store_name

TABLES = ("counts", "contributions", "checkpoints")
ROWS_EACH = 100


@dataclass(frozen=True)
class Sizes:
    observations: tuple[int, ...]
    ledger: tuple[int, ...]  # contributions
    ledger_pool: int  # distinct keys the ledger's contributions draw from


FULL = Sizes((10_000, 100_000, 1_000_000), (1_000, 10_000), 10_000)
QUICK = Sizes((1_000, 10_000), (100, 300), 1_000)


@dataclass(frozen=True)
class Measured:
    store: str
    series: str  # "observations" or "ledger"
    observations: int
    cells: int  # non-zero counts
    contributions: int
    ledger_rows: int  # rows contributed, summed over the ledger
    table_bytes: dict[str, int]  # counts, contributions, checkpoints, and "other" (schema, domains...)
    snapshot_bytes: int  # the npz snapshot, the SDK's default

    @property
    def total_bytes(self) -> int:
        return sum(self.table_bytes.values())


def table_bytes(database_url: str) -> dict[str, int]:
    if database_url.startswith("sqlite"):
        path = database_url.split("///", 1)[1]
        with sqlite3.connect(path) as conn:
            conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            owner = dict(conn.execute("SELECT name, tbl_name FROM sqlite_master"))
            pages = conn.execute("SELECT name, SUM(pgsize) FROM dbstat GROUP BY name").fetchall()
        sizes: dict[str, int] = {}
        for name, size in pages:
            table = owner.get(name, name)
            key = table if table in TABLES else "other"
            sizes[key] = sizes.get(key, 0) + int(size)
        return sizes
    engine = create_engine(database_url)
    query = text(
        "SELECT c.relname, pg_total_relation_size(c.oid) FROM pg_class c JOIN pg_namespace n "
        "ON n.oid = c.relnamespace WHERE n.nspname = 'public' AND c.relkind = 'r'"
    )
    try:
        with engine.connect() as conn:
            rows = conn.execute(query).all()
    finally:
        engine.dispose()
    sizes = {}
    for name, size in rows:
        key = name if name in TABLES else "other"
        sizes[key] = sizes.get(key, 0) + int(size)
    return sizes


def _cells(database_url: str, domain: str) -> int:
    """The domain's non-zero counts."""
    query = text("SELECT COUNT(*) FROM counts WHERE domain_id = (SELECT id FROM domains WHERE name = :name)")
    engine = create_engine(database_url)
    try:
        with engine.connect() as conn:
            return int(conn.execute(query, {"name": domain}).scalar_one())
    finally:
        engine.dispose()


def _grown(
    store: str, series: str, served: tuple[str, str], domain: str, rows: int, before: dict[str, int]
) -> Measured:
    """What one domain added to the store: its tables' bytes since `before`, and its snapshot."""
    db, url = served
    with PriorClient(base_url=url, timeout=600) as client:
        facts = client.get_domain(domain)
    snapshot = httpx.get(f"{url}/v1/domains/{domain}/snapshot", timeout=600)
    snapshot.raise_for_status()
    after = table_bytes(db)
    return Measured(
        store,
        series,
        facts.n_observations,
        _cells(db, domain),
        facts.n_contributions,
        rows,
        {table: after.get(table, 0) - before.get(table, 0) for table in (*TABLES, "other")},
        len(snapshot.content),
    )


def _observations(store: str, served: tuple[str, str], size: int) -> Measured:
    """One Q-function of `size` distinct keys in a domain of its own."""
    rng = np.random.default_rng(size)
    before = table_bytes(served[0])
    with PriorClient(base_url=served[1], timeout=600) as client:
        client.create_domain(f"sized-{size}", ACTIONS)
        client.submit_q_function(f"sized-{size}", rng.normal(size=(size, len(ACTIONS))), pool_keys(size))
    return _grown(store, "observations", served, f"sized-{size}", size, before)


def _ledger(store: str, served: tuple[str, str], contributions: int, pool: int) -> Measured:
    """`contributions` Q-functions over `pool` keys, imported in one request, then one past read."""
    rng = np.random.default_rng(contributions)
    keys, name = pool_keys(pool), f"ledger-{contributions}"
    domain = {"name": name, "actions": ACTIONS, "pseudocount": 1.0, "tie_policy": "split"}
    document = harness.export_document(
        domain,
        (
            (
                list(keys[np.sort(rng.choice(pool, ROWS_EACH, replace=False))]),
                rng.normal(size=(ROWS_EACH, 4)),
                {},
            )
            for _ in range(contributions)
        ),
    )
    before = table_bytes(served[0])
    with PriorClient(base_url=served[1], timeout=600) as client:
        httpx.post(f"{served[1]}/v1/import", content=document, timeout=600).raise_for_status()
        client.snapshot(name, as_of=client.get_domain(name).version - 1)  # builds the checkpoints
    return _grown(store, "ledger", served, name, contributions * ROWS_EACH, before)


def measure(sizes: Sizes, store: str, served: tuple[str, str]) -> list[Measured]:
    """Each size is a domain of its own, costed by what it added to the store's tables."""
    measured = [_observations(store, served, size) for size in sizes.observations]
    return measured + [_ledger(store, served, n, sizes.ledger_pool) for n in sizes.ledger]


def _kib(size: float) -> str:
    return f"{size / 1024:,.0f} KiB" if size < 2**20 * 10 else f"{size / 2**20:,.1f} MiB"


def table(measured: list[Measured]) -> str:
    header = (
        "store, series",
        "observations",
        "cells",
        "contributions (rows)",
        "counts",
        "ledger",
        "checkpoints",
        "other",
        "stored bytes per observation",
        "stored bytes per ledger row",
        "snapshot (npz)",
        "snapshot bytes per 1e6 obs",
    )
    rows = []
    for m in measured:
        t = m.table_bytes
        rows.append(
            (
                f"{store_name(m.store)}, {m.series}",
                f"{m.observations:,}",
                f"{m.cells:,}",
                f"{m.contributions:,} ({m.ledger_rows:,})",
                _kib(t.get("counts", 0)),
                _kib(t.get("contributions", 0)),
                _kib(t.get("checkpoints", 0)),
                _kib(t.get("other", 0)),
                f"{m.total_bytes / m.observations:,.0f}",
                f"{m.total_bytes / m.ledger_rows:,.0f}",
                _kib(m.snapshot_bytes),
                f"{_mib(m.snapshot_bytes / m.observations * 1e6)}",
            )
        )
    return markdown(header, rows)


def _mib(size: float) -> str:
    return f"{size / 2**20:,.1f} MiB"


def _marginal(points: list[tuple[int, int]]) -> str:
    """Bytes added per unit between consecutive sizes: what the next one costs."""
    steps = [f"{(b2 - b1) / (x2 - x1):,.0f}" for (x1, b1), (x2, b2) in itertools.pairwise(points)]
    return ", then ".join(steps)


def _series(measured: list[Measured], store: str, series: str) -> list[Measured]:
    return [m for m in measured if m.store == store and m.series == series]


def growth(measured: list[Measured]) -> str:
    """How each cost grows: the marginal bytes between the sizes measured."""
    lines = []
    for store in dict.fromkeys(m.store for m in measured):
        name = store_name(store)
        sized = _series(measured, store, "observations")
        ledger = _series(measured, store, "ledger")
        if len(sized) > 1:
            stored = _marginal([(m.observations, m.total_bytes) for m in sized])
            snapshot = _marginal([(m.observations, m.snapshot_bytes) for m in sized])
            lines.append(
                f"- {name}: each added observation costs {stored} bytes stored, {snapshot} snapshot bytes"
            )
        if len(ledger) > 1:
            stored = _marginal([(m.ledger_rows, m.total_bytes) for m in ledger])
            snapshots = " / ".join(_kib(m.snapshot_bytes) for m in ledger)
            lines.append(
                f"- {name}: each added ledger row (at a fixed {ledger[0].observations:,} observations) costs "
                f"{stored} bytes stored; the snapshot stays {snapshots}"
            )
    return "\n".join(lines)
