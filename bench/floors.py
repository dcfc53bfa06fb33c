"""The floor: the same counting done in-process with numpy and the raw drivers, no service.

Each floor starts from what the client is given (a list of keys and a q matrix) and ends
with the counts committed, using the cheapest correct steps: a dict pass to encode the keys,
the argmax with split ties, a bincount per cell, one batched upsert in key order.
"""

from __future__ import annotations

import sqlite3
import time

import numpy as np
import orjson
import psycopg

TIE_TOLERANCE = 1e-9
SQLITE_UPSERT = (
    "INSERT INTO counts (obs_key, action, count) VALUES (?, ?, ?) "
    "ON CONFLICT (obs_key, action) DO UPDATE SET count = count + excluded.count"
)
PG_UNNEST_UPSERT = (
    "INSERT INTO counts (obs_key, action, count) "
    "SELECT k, a, c FROM unnest(%s::text[], %s::int[], %s::float8[]) AS t(k, a, c) "
    "ON CONFLICT (obs_key, action) DO UPDATE SET count = counts.count + excluded.count"
)
PG_STAGING = "CREATE TEMPORARY TABLE staging (obs_key text, action int, count float8)"
PG_COPY_UPSERT = (
    "INSERT INTO counts SELECT obs_key, action, count FROM staging "
    "ON CONFLICT (obs_key, action) DO UPDATE SET count = counts.count + excluded.count"
)
COUNTS_TABLE = "CREATE TABLE counts (obs_key VARCHAR(512), action INTEGER, count DOUBLE PRECISION, {})"


def cells(observations: list[str], q: np.ndarray) -> tuple[list[str], list[int], list[float]]:
    """The sorted (key, action, amount) rows a Q-function adds, ties split."""
    index: dict[str, int] = {}
    rows = np.fromiter(
        (index.setdefault(k, len(index)) for k in observations), dtype=np.int64, count=len(observations)
    )
    keys = np.asarray(list(index), dtype=object)
    row_max = q.max(axis=1, keepdims=True)
    tied = q >= row_max - TIE_TOLERANCE * np.maximum(1.0, np.abs(row_max))
    row, action = np.nonzero(tied)
    n_actions = q.shape[1]
    flat = rows[row] * n_actions + action
    amount = 1.0 / tied.sum(axis=1)[row]
    if len(index) * n_actions <= 4 * flat.shape[0]:
        sums = np.bincount(flat, weights=amount, minlength=len(index) * n_actions)
        used = np.flatnonzero(sums)
        values = sums[used]
    else:
        used, inverse = np.unique(flat, return_inverse=True)
        values = np.bincount(inverse, weights=amount)
    key_of = keys[used // n_actions]
    order = np.argsort(key_of, kind="stable")  # key order, as concurrent writers need
    return key_of[order].tolist(), (used % n_actions)[order].tolist(), values[order].tolist()


def sqlite_ingest(path: str, observations: list[str], q: np.ndarray) -> float:
    """Seconds to count a Q-function into a fresh SQLite file (WAL, synchronous=NORMAL)."""
    con = sqlite3.connect(path, isolation_level=None)
    con.execute("PRAGMA journal_mode=WAL")
    con.execute("PRAGMA synchronous=NORMAL")
    con.execute(COUNTS_TABLE.format("PRIMARY KEY (obs_key, action)") + " WITHOUT ROWID")  # as the service
    started = time.perf_counter()
    keys, actions, amounts = cells(observations, q)
    con.execute("BEGIN IMMEDIATE")
    con.executemany(SQLITE_UPSERT, zip(keys, actions, amounts, strict=True))
    con.execute("COMMIT")
    elapsed = time.perf_counter() - started
    con.close()
    return elapsed


def postgres_ingest(url: str, observations: list[str], q: np.ndarray, shape: str = "copy") -> float:
    """Seconds to count a Q-function into an empty PostgreSQL table: COPY into a temporary
    table then one upsert from it (``shape="copy"``), or one unnest upsert (``"unnest"``)."""
    with psycopg.connect(url.replace("postgresql+psycopg", "postgresql")) as con:
        con.execute(COUNTS_TABLE.format("PRIMARY KEY (obs_key, action)"))
        con.commit()
        started = time.perf_counter()
        keys, actions, amounts = cells(observations, q)
        if shape == "unnest":
            con.execute(PG_UNNEST_UPSERT, (keys, actions, amounts))
        else:
            con.execute(PG_STAGING)
            with con.cursor().copy("COPY staging FROM STDIN") as copy:
                for row in zip(keys, actions, amounts, strict=True):
                    copy.write_row(row)
            con.execute(PG_COPY_UPSERT)
        con.commit()
        return time.perf_counter() - started


def sqlite_lookup(path: str, keys: list[str], n_actions: int, seed: int) -> float:
    """Seconds to read `keys`' counts and draw a Dirichlet sample per key, in-process."""
    con = sqlite3.connect(path, isolation_level=None)
    started = time.perf_counter()
    position = {k: i for i, k in enumerate(keys)}
    alpha = np.ones((len(keys), n_actions))
    for start in range(0, len(keys), 30_000):
        part = keys[start : start + 30_000]
        marks = ",".join("?" * len(part))
        for key, action, count in con.execute(
            f"SELECT obs_key, action, count FROM counts WHERE obs_key IN ({marks})", part
        ):
            alpha[position[key], action] += count
    gamma = np.random.default_rng(seed).standard_gamma(alpha)
    _ = gamma / gamma.sum(axis=1, keepdims=True)
    elapsed = time.perf_counter() - started
    con.close()
    return elapsed


def sqlite_lookup_json(path: str, keys: list[str], n_actions: int, seed: int) -> float:
    """`sqlite_lookup` with the statement the service uses: the keys as one JSON array, each
    row naming its key's position, mapped back in numpy. The query figure's floor: the
    cheapest in-process way known, so the service's own statement is not credited as its
    gain over a slower floor (`sqlite_lookup`, printed beside it)."""
    con = sqlite3.connect(path, isolation_level=None)
    started = time.perf_counter()
    alpha = np.ones((len(keys), n_actions))
    rows = con.execute(
        "SELECT j.key, c.action, c.count FROM json_each(?) j CROSS JOIN counts c ON c.obs_key = j.value",
        (orjson.dumps(keys).decode(),),
    ).fetchall()
    if rows:
        place, action, count = zip(*rows, strict=True)
        np.add.at(alpha, (np.asarray(place), np.asarray(action)), count)
    gamma = np.random.default_rng(seed).standard_gamma(alpha)
    _ = gamma / gamma.sum(axis=1, keepdims=True)
    elapsed = time.perf_counter() - started
    con.close()
    return elapsed
