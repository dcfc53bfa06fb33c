"""The counts table, and the only module that reads or writes it: one statement per batch, for
SQLite and PostgreSQL alike.

A domain with a half-life keeps two more columns per cell beside the count: its forward-
decayed count and a bound on that one's rounding error (`counting.forward_decay` computes
what goes in them; here they are only stored, summed and read)."""

import functools
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import orjson
from sqlalchemy import Connection

from .delta import Delta
from .key_arrays import padded

ZERO_TOLERANCE = 1e-9  # a count this close to zero after a retraction is gone
SQLITE_BATCH = 50_000
SQLITE_IN_LIMIT = 30_000
#: The unit roundoff: one addition of the decayed column adds at most this times its result
#: to its error, which `decayed_slack` adds up in the same statement.
UNIT = 2.0**-53


def _decayed_sums(row: str) -> str:
    """The SET clause of an upsert of the decayed columns; `row` names the stored row."""
    return (
        f"count = {row}count + excluded.count, decayed = {row}decayed + excluded.decayed, "
        f"decayed_slack = {row}decayed_slack + excluded.decayed_slack"
        f" + {UNIT!r} * abs({row}decayed + excluded.decayed)"
    )


_SQLITE_DECAYED_UPSERT = (
    "INSERT INTO counts (domain_id, obs_key, action, count, decayed, decayed_slack) "
    "VALUES ({:d}, ?, ?, ?, ?, ?) ON CONFLICT (domain_id, obs_key, action) DO UPDATE SET " + _decayed_sums("")
)

_SQLITE_UPSERT = (  # the domain id is an int literal: binding it per row cost ~15% of the upsert
    "INSERT INTO counts (domain_id, obs_key, action, count) VALUES ({:d}, ?, ?, ?) "
    "ON CONFLICT (domain_id, obs_key, action) DO UPDATE SET count = count + excluded.count"
)
# PostgreSQL: COPY the delta into a session-private staging table, then one upsert from it.
# COPY parses rows far cheaper than binding three arrays to unnest (about 1.3x the rows/s).
# A temporary table uses local buffers, so its sequential scan never starts mid-table (no
# synchronised scans): rows are upserted in the order they were copied, i.e. key order.
_PG_STAGING = "CREATE TEMPORARY TABLE IF NOT EXISTS delta_staging (obs_key text, action int, count float8)"
_PG_COPY = "COPY delta_staging (obs_key, action, count) FROM STDIN"
_PG_UPSERT = (
    "INSERT INTO counts (domain_id, obs_key, action, count) "
    "SELECT {:d}, obs_key, action, count FROM delta_staging "
    "ON CONFLICT (domain_id, obs_key, action) DO UPDATE SET count = counts.count + excluded.count"
)
_PG_DECAYED_STAGING = (
    "CREATE TEMPORARY TABLE IF NOT EXISTS decayed_staging "
    "(obs_key text, action int, count float8, decayed float8, decayed_slack float8)"
)
_PG_DECAYED_COPY = "COPY decayed_staging (obs_key, action, count, decayed, decayed_slack) FROM STDIN"
_PG_DECAYED_UPSERT = (
    "INSERT INTO counts (domain_id, obs_key, action, count, decayed, decayed_slack) "
    "SELECT {:d}, obs_key, action, count, decayed, decayed_slack FROM decayed_staging "
    "ON CONFLICT (domain_id, obs_key, action) DO UPDATE SET " + _decayed_sums("counts.")
)


def _chunks(n: int, size: int) -> Iterator[slice]:
    for start in range(0, n, size):
        yield slice(start, min(start + size, n))


def add_delta(conn: Connection, domain_id: int, delta: Delta, decayed: "Decayed | None" = None) -> None:
    """Add a delta with batched upserts in key order (so PostgreSQL writers cannot deadlock),
    and, for a domain with a half-life, its decayed amounts to the decayed column."""
    if decayed is not None:
        _add_decayed(conn, domain_id, delta, decayed)
        return
    keys = delta.row_keys().tolist()
    actions = delta.action.tolist()
    amounts = delta.count.tolist()
    if conn.dialect.name == "sqlite":
        upsert = _SQLITE_UPSERT.format(int(domain_id))
        for part in _chunks(len(keys), SQLITE_BATCH):
            rows = zip(keys[part], actions[part], amounts[part], strict=True)
            conn.exec_driver_sql(upsert, list(rows))
    else:
        conn.exec_driver_sql(_PG_STAGING)
        raw = conn.connection.driver_connection
        with raw.cursor() as cursor, cursor.copy(_PG_COPY) as copy:  # type: ignore[union-attr]
            for row in zip(keys, actions, amounts, strict=True):
                copy.write_row(row)
        conn.exec_driver_sql(_PG_UPSERT.format(int(domain_id)))
        conn.exec_driver_sql("TRUNCATE delta_staging")  # empty for the next delta of this transaction


@dataclass(frozen=True)
class Decayed:
    """A delta's decayed amounts, one per cell, and the rounding error each already carries."""

    amount: np.ndarray
    slack: np.ndarray

    def negated(self) -> "Decayed":
        return Decayed(-self.amount, self.slack)


def _add_decayed(conn: Connection, domain_id: int, delta: Delta, decayed: Decayed) -> None:
    keys = delta.row_keys().tolist()
    columns = (delta.action.tolist(), delta.count.tolist(), decayed.amount.tolist(), decayed.slack.tolist())
    if conn.dialect.name == "sqlite":
        upsert = _SQLITE_DECAYED_UPSERT.format(int(domain_id))
        for part in _chunks(len(keys), SQLITE_BATCH):
            conn.exec_driver_sql(upsert, list(zip(keys[part], *(c[part] for c in columns), strict=True)))
        return
    conn.exec_driver_sql(_PG_DECAYED_STAGING)
    raw = conn.connection.driver_connection
    with raw.cursor() as cursor, cursor.copy(_PG_DECAYED_COPY) as copy:  # type: ignore[union-attr]
        for row in zip(keys, *columns, strict=True):
            copy.write_row(row)
    conn.exec_driver_sql(_PG_DECAYED_UPSERT.format(int(domain_id)))
    conn.exec_driver_sql("TRUNCATE decayed_staging")


def remove_delta(conn: Connection, domain_id: int, delta: Delta, decayed: Decayed | None = None) -> None:
    """Subtract a delta exactly, then drop the rows it brought back to zero (counts stay sparse)."""
    add_delta(conn, domain_id, delta.negated(), None if decayed is None else decayed.negated())
    keys = delta.keys.tolist()
    if conn.dialect.name == "sqlite":
        for part in _chunks(len(keys), SQLITE_IN_LIMIT):
            marks = ",".join("?" * (part.stop - part.start))
            conn.exec_driver_sql(
                f"DELETE FROM counts WHERE domain_id = ? AND obs_key IN ({marks}) AND abs(count) < ?",
                (domain_id, *keys[part], ZERO_TOLERANCE),
            )
    else:
        conn.exec_driver_sql(
            "DELETE FROM counts WHERE domain_id = %s AND obs_key = ANY(%s) AND abs(count) < %s",
            (domain_id, keys, ZERO_TOLERANCE),
        )


def rescale_decayed(conn: Connection, domain_id: int, factor: float, factor_error: float) -> None:
    """Multiply a domain's decayed column by `factor` (a rebase), in one statement; each
    cell's slack grows by the product's rounding and `factor`'s own relative error."""
    conn.exec_driver_sql(
        _param(
            "UPDATE counts SET decayed = decayed * {0}, "
            "decayed_slack = decayed_slack * {0} + {0} * abs(decayed * {0}) WHERE domain_id = {0}",
            conn,
        ),
        (factor, factor, UNIT + factor_error, factor, domain_id),
    )


def imprecise_keys(
    conn: Connection, domain_id: int, keys: list[str], relative: float, floor: float
) -> list[str]:
    """Those of `keys` with a cell whose decayed count's error bound passes `relative` of it
    (plus `floor`): after a retraction, what cancelled out left too little to trust."""
    found: list[str] = []
    test = "decayed_slack > {0} * abs(decayed) + {0}"
    for part in _chunks(len(keys), SQLITE_IN_LIMIT):
        if conn.dialect.name == "sqlite":
            marks = ",".join("?" * (part.stop - part.start))
            sql = f"SELECT DISTINCT obs_key FROM counts WHERE domain_id = ? AND obs_key IN ({marks}) AND "
            params: tuple[Any, ...] = (domain_id, *keys[part], relative, floor)
        else:
            sql = "SELECT DISTINCT obs_key FROM counts WHERE domain_id = %s AND obs_key = ANY(%s) AND "
            params = (domain_id, keys[part], relative, floor)
        rows = conn.exec_driver_sql(sql + _param(test, conn), params).all()
        found.extend(row[0] for row in rows)
    return sorted(found)


def set_decayed(conn: Connection, domain_id: int, keys: list[str], cells: Delta, slack: np.ndarray) -> None:
    """Overwrite the decayed column of every cell of `keys`: `cells` holds the new values (a
    cell of those keys that it lacks has no live contribution left: zero)."""
    for part in _chunks(len(keys), SQLITE_IN_LIMIT):
        if conn.dialect.name == "sqlite":
            marks = ",".join("?" * (part.stop - part.start))
            conn.exec_driver_sql(
                "UPDATE counts SET decayed = 0, decayed_slack = 0 "
                f"WHERE domain_id = ? AND obs_key IN ({marks})",
                (domain_id, *keys[part]),
            )
        else:
            conn.exec_driver_sql(
                "UPDATE counts SET decayed = 0, decayed_slack = 0 WHERE domain_id = %s AND obs_key = ANY(%s)",
                (domain_id, keys[part]),
            )
    rows = zip(
        cells.count.tolist(), slack.tolist(), cells.row_keys().tolist(), cells.action.tolist(), strict=True
    )
    if cells.n_cells:
        conn.exec_driver_sql(
            _param(
                "UPDATE counts SET decayed = {0}, decayed_slack = {0} "
                f"WHERE domain_id = {int(domain_id):d} AND obs_key = {{0}} AND action = {{0}}",
                conn,
            ),
            list(rows),
        )


SNAPSHOT_CHUNK = 65_536


def counts_for_keys(
    cursor: Any, sqlite: bool, domain_id: int, keys: list[str], n_actions: int
) -> tuple[np.ndarray, np.ndarray]:
    """Counts matrix (len(keys) x A) for the given keys, and which have any counts.

    It runs on a DBAPI cursor (see `db.dbapi_read`): look-ups are the hottest read.
    """
    matrix, known, _ = _cells_for_keys(cursor, sqlite, "c.count", "", domain_id, keys, n_actions)
    return matrix, known


#: The decayed cells with the version and base they are as of, in one statement: PostgreSQL
#: reads each statement from one snapshot, so a rebase or a write never comes between them.
_DECAYED_COLUMNS = "c.decayed, d.version, d.decay_base"
_DECAYED_JOIN = "JOIN domains d ON d.id = c.domain_id"


def decayed_for_keys(
    cursor: Any, sqlite: bool, domain_id: int, keys: list[str], n_actions: int
) -> tuple[np.ndarray, np.ndarray, tuple[int, int] | None]:
    """`counts_for_keys` of the forward-decayed column, and the (version, base) the stored
    values are as of (None when no key has any)."""
    matrix, known, row = _cells_for_keys(
        cursor, sqlite, _DECAYED_COLUMNS, _DECAYED_JOIN, domain_id, keys, n_actions
    )
    return matrix, known, None if row is None else (int(row[1]), int(row[2]))


#: SQLite gets the keys as one JSON array, and each row names its cell in one column (its
#: key's position in it times A, plus its action): rows map back to keys in numpy, with no
#: dict look-up per row (10,000 keys: 17 ms against 27 ms for `IN (?, ...)` and a dict), and
#: no statement comes near the limit on parameters. CROSS JOIN keeps the keys the outer loop,
#: each one a probe of the primary key.
_SQLITE_CELLS = (
    "SELECT j.key * {n_actions:d} + c.action, {columns} FROM json_each(?) j CROSS JOIN counts c {join} "
    "WHERE c.domain_id = ? AND c.obs_key = j.value"
)
_PG_CELLS = (
    "SELECT c.obs_key, c.action, {columns} FROM counts c {join} "
    "WHERE c.domain_id = %s AND c.obs_key = ANY(%s)"
)
#: SQLite rows become arrays this many at a time, so a big look-up's row tuples never pile
#: up: 10,000 at once set off ~14 of the garbage collector's young passes, and in a server,
#: every ~15 such look-ups, a full pass over its ~150,000 long-lived objects (~100 ms: most of
#: the 10,000-key look-up's mean time there, and why it ran slower in a server than alone).
ROW_CHUNK = 500


def _cells_for_keys(
    cursor: Any, sqlite: bool, columns: str, join: str, domain_id: int, keys: list[str], n_actions: int
) -> tuple[np.ndarray, np.ndarray, tuple[Any, ...] | None]:
    """The cells of `keys`' rows, and the `columns` of one of the rows (None if none matched)."""
    distinct = list(dict.fromkeys(keys))
    repeated = len(distinct) < len(keys)
    position = {key: i for i, key in enumerate(distinct)} if repeated or not sqlite else {}
    if sqlite:
        cells, values, row = _sqlite_cells(cursor, columns, join, domain_id, distinct, n_actions)
    else:
        cursor.execute(_PG_CELLS.format(columns=columns, join=join), (domain_id, distinct))
        rows = cursor.fetchall()
        keys_of, actions, values_of = list(zip(*rows, strict=True))[:3] if rows else ((), (), ())
        places = np.fromiter(map(position.__getitem__, keys_of), np.int64, len(rows))
        cells = places * n_actions + np.asarray(actions, dtype=np.int64)
        values = np.asarray(values_of, dtype=np.float64)
        row = tuple(rows[0][2:]) if rows else None
    matrix = np.zeros((len(distinct), n_actions), dtype=np.float64)
    matrix.flat[cells] = values
    known = np.zeros(len(distinct), dtype=bool)
    known[cells // n_actions] = True
    if repeated:  # a repeated key shares the first one's row
        first = np.array([position[o] for o in keys])
        matrix, known = matrix[first], known[first]
    return matrix, known, row


def _sqlite_cells(
    cursor: Any, columns: str, join: str, domain_id: int, distinct: list[str], n_actions: int
) -> tuple[np.ndarray, np.ndarray, tuple[Any, ...] | None]:
    """Every row's cell and value (the first of `columns`) as arrays, and its first row's `columns`.
    The keys go as text: SQLite 3.45 and later read a BLOB argument as its binary JSONB."""
    cursor.execute(
        _SQLITE_CELLS.format(n_actions=n_actions, columns=columns, join=join),
        (orjson.dumps(distinct).decode(), domain_id),
    )
    row_type = _row_type(len(cursor.description))
    parts = []
    while chunk := cursor.fetchmany(ROW_CHUNK):
        parts.append(np.array(chunk, dtype=row_type))
        if len(chunk) < ROW_CHUNK:
            break  # the last one: no need to ask again
        del chunk
    if not parts:
        return np.zeros(0, dtype=np.int64), np.zeros(0), None
    rows = parts[0] if len(parts) == 1 else np.concatenate(parts)  # ~6 us: most of a one-key read
    return rows["cell"], rows["value"], tuple(rows[0].tolist()[1:])


@functools.cache
def _row_type(n_columns: int) -> np.dtype:
    """A look-up row: its cell, its value, then any other columns as they are."""
    others = [(f"column{i}", object) for i in range(2, n_columns)]
    return np.dtype([("cell", np.int64), ("value", np.float64), *others])


def all_counts(conn: Connection, domain_id: int, n_actions: int) -> tuple[list[str], np.ndarray]:
    """Every stored observation of a domain with its counts row, sorted by key."""
    keys, matrix = all_counts_arrays(conn, domain_id, n_actions)
    return keys.tolist(), matrix


def all_counts_arrays(
    conn: Connection, domain_id: int, n_actions: int, decayed: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """`all_counts` as arrays, for snapshots of millions of keys: numpy turns each
    chunk of the driver's rows into a structured array in C (only one chunk of row objects
    lives at once), and the rows come grouped by key, so keys need no sort, only a
    comparison. Keys come back in code-point order, which binary searches of them rely on:
    SQLite's order is that; a PostgreSQL database's collation may not be (`en_US`: "a A
    a-c ab B"), and then the keys are sorted here (a check of 1e6 keys costs ~10 ms).
    `decayed`: the forward-decayed column instead (the caller's transaction reads its base)."""
    column = "decayed" if decayed else "count"
    cursor = conn.connection.cursor()
    try:
        rows_of = _snapshot_rows(conn, cursor, domain_id)
        if rows_of is None:
            return np.array([], dtype=str), np.zeros((0, n_actions))
        row_type = rows_of[0]
        cursor.execute(
            _param(
                f"SELECT obs_key, action, {column} FROM counts WHERE domain_id = {{}} ORDER BY obs_key", conn
            ),
            (domain_id,),
        )
        parts = []
        while chunk := cursor.fetchmany(SNAPSHOT_CHUNK):
            parts.append(np.array(chunk, dtype=row_type))
            del chunk
    finally:
        cursor.close()
    rows = np.concatenate(parts)
    del parts
    starts = np.empty(rows.shape[0], dtype=bool)
    starts[0] = True
    np.not_equal(rows["key"][1:], rows["key"][:-1], out=starts[1:])
    keys = rows["key"][starts]
    matrix = np.zeros((keys.shape[0], n_actions))
    matrix[np.cumsum(starts) - 1, rows["action"]] = rows["count"]
    if conn.dialect.name != "sqlite" and not bool(np.all(keys[1:] > keys[:-1])):
        order = np.argsort(keys, kind="stable")
        keys, matrix = keys[order], matrix[order]
    return keys, matrix


def _snapshot_rows(conn: Connection, cursor: Any, domain_id: int) -> tuple[np.dtype, int] | None:
    """The structured dtype `all_counts_arrays` reads the domain's rows into, its keys
    fixed-width unless one long key would pad all the others, and how many rows it has
    (None: none)."""
    length = "length" if conn.dialect.name == "sqlite" else "char_length"
    cursor.execute(
        _param(
            f"SELECT max({length}(obs_key)), sum({length}(obs_key)), count(*)"
            " FROM counts WHERE domain_id = {}",
            conn,
        ),
        (domain_id,),
    )
    width, total, n_rows = cursor.fetchone()  # an aggregate always has a row
    if width is None:
        return None
    key_type = object if padded(int(width), int(n_rows), int(total)) else f"U{width}"
    return np.dtype([("key", key_type), ("action", np.int64), ("count", np.float64)]), int(n_rows)


def rows_bytes(conn: Connection, domain_id: int) -> int:
    """The memory `all_counts_arrays` takes for the domain's rows while it reads them: what a
    load checks against its bound before it reads them (the table it makes is checked too)."""
    cursor = conn.connection.cursor()
    try:
        rows = _snapshot_rows(conn, cursor, domain_id)
    finally:
        cursor.close()
    return 0 if rows is None else rows[1] * rows[0].itemsize


def n_observations(conn: Connection, domain_id: int) -> int:
    return int(
        conn.exec_driver_sql(
            _param("SELECT COUNT(DISTINCT obs_key) FROM counts WHERE domain_id = {}", conn),
            (domain_id,),
        ).scalar_one()
    )


def forget_domain(conn: Connection, domain_id: int) -> None:
    """Delete a domain's counts (`domains.remove`, under its lock)."""
    conn.exec_driver_sql(_param("DELETE FROM counts WHERE domain_id = {}", conn), (domain_id,))


def _param(sql: str, conn: Connection) -> str:
    return sql.format("?" if conn.dialect.name == "sqlite" else "%s")
