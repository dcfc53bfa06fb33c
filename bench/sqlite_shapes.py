"""Which SQLite table shape counts 1M distinct keys fastest? Each shape against today's.

Every shape starts from the same sorted cells (``floors.cells``: the dict pass, argmax with
split ties, aggregation, key order) and ends with them committed in a fresh WAL file with
``synchronous=NORMAL``, as the service writes. Shapes run interleaved, ``--repeats`` times,
and the median is kept; each is printed as rows/s (cells included) and as a ratio to the
current shape (``PRIMARY KEY (obs_key, action) WITHOUT ROWID``, 4 KiB pages) in the same run.
Run: ``.venv/bin/python bench/sqlite_shapes.py [--rows 1000000] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import sqlite3
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass

import floors
from figures import many_key_q

Cells = tuple[list[str], list[int], list[float]]
UPSERT, COUNTS_TABLE = floors.SQLITE_UPSERT, floors.COUNTS_TABLE
COUNTS = COUNTS_TABLE.format("PRIMARY KEY (obs_key, action)") + " WITHOUT ROWID"
STAGE = "CREATE TEMPORARY TABLE stage (obs_key TEXT, action INTEGER, count REAL)"
STAGE_ROWS = "INSERT INTO stage VALUES (?, ?, ?)"


@dataclass(frozen=True)
class Shape:
    name: str
    setup: tuple[str, ...]  # pragmas and DDL on the empty file
    write: Callable[[sqlite3.Connection, Cells], None]  # inside BEGIN IMMEDIATE .. COMMIT


def upsert_rows(con: sqlite3.Connection, cells: Cells) -> None:
    """Today's write: one executemany of the upsert, in key order."""
    con.executemany(UPSERT, zip(*cells, strict=True))


def staged_upsert(con: sqlite3.Connection, cells: Cells) -> None:
    """Plain inserts into a temporary table, then one upsert from it (as PostgreSQL's COPY)."""
    con.execute(STAGE)
    con.executemany(STAGE_ROWS, zip(*cells, strict=True))
    con.execute(
        "INSERT INTO counts SELECT obs_key, action, count FROM stage WHERE true "
        "ON CONFLICT (obs_key, action) DO UPDATE SET count = count + excluded.count"
    )
    con.execute("DROP TABLE stage")


def dictionary_upsert(con: sqlite3.Connection, cells: Cells) -> None:
    """Integer ids from a key dictionary: new keys get ids, the counts are keyed by id."""
    con.execute(STAGE)
    con.executemany(STAGE_ROWS, zip(*cells, strict=True))
    con.execute(
        "INSERT INTO keys (obs_key) SELECT DISTINCT obs_key FROM stage WHERE true ON CONFLICT DO NOTHING"
    )
    con.execute(
        "INSERT INTO counts SELECT k.key_id, s.action, s.count FROM stage s JOIN keys k USING (obs_key) "
        "WHERE true ON CONFLICT (key_id, action) DO UPDATE SET count = count + excluded.count"
    )
    con.execute("DROP TABLE stage")


DICTIONARY = (
    "CREATE TABLE keys (key_id INTEGER PRIMARY KEY, obs_key VARCHAR(512) NOT NULL UNIQUE)",
    "CREATE TABLE counts (key_id INTEGER, action INTEGER, count DOUBLE PRECISION, "
    "PRIMARY KEY (key_id, action)) WITHOUT ROWID",
)
SHAPES = [
    Shape("current: PK (obs_key, action) WITHOUT ROWID, 4 KiB pages", (COUNTS,), upsert_rows),
    Shape("16 KiB pages", ("PRAGMA page_size=16384", COUNTS), upsert_rows),
    Shape("64 KiB pages", ("PRAGMA page_size=65536", COUNTS), upsert_rows),
    Shape("64 MiB page cache", ("PRAGMA cache_size=-65536", COUNTS), upsert_rows),
    Shape(
        "rowid table + unique index", (floors.COUNTS_TABLE.format("UNIQUE (obs_key, action)"),), upsert_rows
    ),
    Shape("staged: temp table, one upsert", (COUNTS,), staged_upsert),
    Shape("staged, 64 MiB page cache", ("PRAGMA cache_size=-65536", COUNTS), staged_upsert),
    Shape("key dictionary: integer ids, PK (key_id, action)", DICTIONARY, dictionary_upsert),
]


def ingest(shape: Shape, folder: str, observations: list[str], q: object) -> tuple[float, float]:
    """Seconds from the client's keys and q to the cells, and from the cells to committed
    counts, in a fresh file."""
    con = sqlite3.connect(f"{folder}/{id(shape)}-{time.monotonic_ns()}.sqlite", isolation_level=None)
    pragmas = [s for s in shape.setup if s.startswith("PRAGMA")]  # page_size before the first write
    ddl = [s for s in shape.setup if s not in pragmas]
    for statement in [*pragmas, "PRAGMA journal_mode=WAL", "PRAGMA synchronous=NORMAL", *ddl]:
        con.execute(statement)
    started = time.perf_counter()
    cells = floors.cells(observations, q)  # type: ignore[arg-type]
    counted = time.perf_counter()
    con.execute("BEGIN IMMEDIATE")
    shape.write(con, cells)
    con.execute("COMMIT")
    written = time.perf_counter()
    con.close()
    return counted - started, written - counted


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    observations, q = many_key_q(args.rows)
    total: dict[str, list[float]] = {shape.name: [] for shape in SHAPES}
    write: dict[str, list[float]] = {shape.name: [] for shape in SHAPES}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(args.repeats):  # interleaved: drift on a shared machine hits every shape
            for shape in SHAPES:
                counting, writing = ingest(shape, folder, observations, q)
                total[shape.name].append(counting + writing)
                write[shape.name].append(writing)
    base, base_write = (statistics.median(x[SHAPES[0].name]) for x in (total, write))
    print(f"{args.rows:,} distinct keys, median of {args.repeats}: cells and write | the write alone")
    for shape in SHAPES:
        mid, mid_write = statistics.median(total[shape.name]), statistics.median(write[shape.name])
        print(
            f"  {shape.name:50s} {args.rows / mid:>9,.0f} rows/s {base / mid:.2f}x current"
            f" | {mid_write:.2f} s {base_write / mid_write:.2f}x current"
        )


if __name__ == "__main__":
    main()
