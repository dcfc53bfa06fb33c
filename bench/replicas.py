"""Reads from a PostgreSQL streaming replica against reads from the primary, in the same run.

Run: ``.venv/bin/python bench/replicas.py`` (about 5 minutes; ``--seconds 2 --repeats 1`` for a
smoke run).
It starts a standby of the local PostgreSQL (``tests/replica_support.py``: ``pg_basebackup -R``,
``pg_ctl``), puts one domain of 10,000 observation keys in a fresh database, and serves it with
two ``priorstore serve`` processes (one worker each): one without ``READ_DATABASE_URL``, one
with the standby. Each read is measured on both in turn, with the same load, and
``pg_stat_database`` says how many transactions each database ran for it. The standby shares
the machine's cores with the primary, the servers and the load: the figures say what routing
costs and how much of the reading leaves the primary, not what a second machine adds.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from contextlib import ExitStack
from dataclasses import dataclass

import httpx
import numpy as np
from sqlalchemy import create_engine, make_url, text
from sqlalchemy.pool import NullPool

BENCH = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [BENCH, os.path.dirname(BENCH)]  # the benches, and the repository (for tests/)

from tests.replica_support import Standby  # noqa: E402 (after the path is set)

import harness  # noqa: E402
import load  # noqa: E402

KEYS = 10_000
CONNECTIONS = 16
DOMAIN = "bench"


def _seed(base_url: str) -> int:
    """The domain and its keys, in one Q-function; returns the domain's version."""
    with httpx.Client(base_url=base_url, timeout=120) as http:
        http.post("/v1/domains", json={"name": DOMAIN, "actions": list("NSEW")}).raise_for_status()
        q = np.random.default_rng(0).normal(size=(KEYS, 4)).tolist()
        body = {"observations": [f"o{i:05d}" for i in range(KEYS)], "q": q}
        answer = http.post(f"/v1/domains/{DOMAIN}/q-functions", json=body)
        answer.raise_for_status()
        return int(answer.json()["version"])


def _transactions(url: str) -> int:
    """Transactions this database has run, committed or not, as its statistics have them so far."""
    engine = create_engine(url, poolclass=NullPool)
    name = make_url(url).database
    with engine.connect() as conn:
        count = conn.execute(
            text("SELECT xact_commit + xact_rollback FROM pg_stat_database WHERE datname = :name"),
            {"name": name},
        ).scalar_one()
    engine.dispose()
    return int(count)


@dataclass(frozen=True)
class Measured:
    """One read on one server over the repeats: medians, and the transactions per request each
    database ran (the statistics are flushed about once a second: read after a pause)."""

    rate: float
    p50_ms: float
    p99_ms: float
    errors: int
    transactions: dict[str, float]


def _measured(
    url: str, seconds: float, headers: dict[str, str], databases: dict[str, str]
) -> tuple[load.LoadResult, dict[str, int]]:
    time.sleep(1.5)
    before = {name: _transactions(db) for name, db in databases.items()}
    result = load.closed_loop(url, CONNECTIONS, seconds, headers)
    time.sleep(1.5)
    return result, {name: _transactions(db) - before[name] for name, db in databases.items()}


def _compared(
    urls: tuple[str, str], seconds: float, repeats: int, headers: dict[str, str], databases: dict[str, str]
) -> tuple[Measured, Measured]:
    """The same load on both servers, one after the other, `repeats` times."""
    runs: tuple[list[tuple[load.LoadResult, dict[str, int]]], ...] = ([], [])
    for _ in range(repeats):
        for url, found in zip(urls, runs, strict=True):
            found.append(_measured(url, seconds, headers, databases))
    return _summary(runs[0], seconds, databases), _summary(runs[1], seconds, databases)


def _summary(
    found: list[tuple[load.LoadResult, dict[str, int]]], seconds: float, databases: dict[str, str]
) -> Measured:
    requests = max(1.0, sum(result.rate * seconds for result, _ in found))
    return Measured(
        float(np.median([result.rate for result, _ in found])),
        float(np.median([result.p50_ms for result, _ in found])),
        float(np.median([result.p99_ms for result, _ in found])),
        sum(result.errors for result, _ in found),
        {name: sum(tx[name] for _, tx in found) / requests for name in databases},
    )


def _write(base_url: str) -> int:
    with httpx.Client(base_url=base_url, timeout=60) as http:
        answer = http.post(
            f"/v1/domains/{DOMAIN}/q-functions", json={"observations": ["new"], "q": [[1, 0, 0, 0]]}
        )
        answer.raise_for_status()
        return int(answer.json()["version"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="load per run of a read on a server")
    parser.add_argument("--repeats", type=int, default=3, help="runs per read and server (medians)")
    args = parser.parse_args()
    with ExitStack() as stack:
        standby = stack.enter_context(Standby.create())
        database = stack.enter_context(harness.postgres_store())
        databases = {"primary": database, "replica": standby.url(database)}
        primary_only, _ = stack.enter_context(harness.priorstore(database, ACCESS_LOG="false"))
        version = _seed(primary_only)
        standby.wait_caught_up()
        routed, _ = stack.enter_context(
            harness.priorstore(database, ACCESS_LOG="false", READ_DATABASE_URL=databases["replica"])
        )
        tag = httpx.get(f"{primary_only}/v1/domains/{DOMAIN}/snapshot").headers["etag"]
        look_up = f"/v1/domains/{DOMAIN}/priors?obs=o00042"
        reads: list[tuple[str, str, dict[str, str]]] = [
            ("1-key look-up", look_up, {}),
            ("snapshot revalidation (304)", f"/v1/domains/{DOMAIN}/snapshot", {"If-None-Match": tag}),
            ("1-key look-up, min_version (replica caught up)", f"{look_up}&min_version={version}", {}),
            ("1-key look-up as of the version", f"{look_up}&as_of={version}", {}),
        ]
        rows = []
        for name, path, headers in reads:
            measured = _compared(
                (primary_only + path, routed + path), args.seconds, args.repeats, headers, databases
            )
            rows.append((name, *measured))
        # A replica behind min_version: the read goes on to the primary, after asking the replica.
        standby.pause_replay()
        try:
            path = f"{look_up}&min_version={_write(primary_only)}"
            measured = _compared(
                (primary_only + path, routed + path), args.seconds, args.repeats, {}, databases
            )
            rows.append(("1-key look-up, min_version (replica paused behind)", *measured))
        finally:
            standby.resume_replay()
    print(
        f"{KEYS:,} keys, {CONNECTIONS} connections, one worker each; medians of {args.repeats} runs "
        f"of {args.seconds:g} s per read and server, taken in turn"
    )
    print(
        "| read | primary only: req/s, p50, p99 | with the replica: req/s, p50, p99 | rate ratio |"
        " primary tx/request (primary only -> with replica) | replica tx/request | errors |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, base, replica in rows:
        print(
            f"| {name} | {base.rate:,.0f}, {base.p50_ms:.1f} ms, {base.p99_ms:.1f} ms "
            f"| {replica.rate:,.0f}, {replica.p50_ms:.1f} ms, {replica.p99_ms:.1f} ms "
            f"| {replica.rate / base.rate:.2f}x "
            f"| {base.transactions['primary']:.2f} -> {replica.transactions['primary']:.2f} "
            f"| {replica.transactions['replica']:.2f} "
            f"| {base.errors} / {replica.errors} |"
        )
    errors = sum(base.errors + replica.errors for _, base, replica in rows)
    print("errors: responses of 400 or more (primary only / with the replica); tx: transactions")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
