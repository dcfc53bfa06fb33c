"""The decay_keys table, and the only module that reads or writes it: for a domain with a
half-life, which contributions touched each observation key (`models.DecayKey`)."""

from collections.abc import Sequence
from typing import Any

import numpy as np
from sqlalchemy import Connection

SQLITE_BATCH = 50_000
SQLITE_IN_LIMIT = 30_000


def add(conn: Connection, domain_id: int, touched: Sequence[tuple[int, np.ndarray]]) -> None:
    """Record each contribution's keys (its delta's distinct keys), in the writer's transaction."""
    rows = [(key, contribution_id) for contribution_id, keys in touched for key in keys.tolist()]
    if not rows:
        return
    if conn.dialect.name == "sqlite":
        insert = (
            f"INSERT INTO decay_keys (domain_id, obs_key, contribution_id) VALUES ({int(domain_id):d}, ?, ?)"
        )
        for start in range(0, len(rows), SQLITE_BATCH):
            conn.exec_driver_sql(insert, rows[start : start + SQLITE_BATCH])
        return
    raw = conn.connection.driver_connection
    copy_rows = "COPY decay_keys (domain_id, obs_key, contribution_id) FROM STDIN"
    with raw.cursor() as cursor, cursor.copy(copy_rows) as copy:  # type: ignore[union-attr]
        for key, contribution_id in rows:
            copy.write_row((domain_id, key, contribution_id))


def contributions(conn: Connection, domain_id: int, keys: Sequence[str]) -> set[int]:
    """The contributions that touched any of `keys`."""
    found: set[int] = set()
    distinct = sorted(set(keys))
    for start in range(0, len(distinct), SQLITE_IN_LIMIT):
        part = distinct[start : start + SQLITE_IN_LIMIT]
        if conn.dialect.name == "sqlite":
            marks = ",".join("?" * len(part))
            sql = f"SELECT contribution_id FROM decay_keys WHERE domain_id = ? AND obs_key IN ({marks})"
            rows = conn.exec_driver_sql(sql, (domain_id, *part))
        else:
            sql = "SELECT contribution_id FROM decay_keys WHERE domain_id = %s AND obs_key = ANY(%s)"
            rows = conn.exec_driver_sql(sql, (domain_id, part))
        found.update(row[0] for row in rows)
    return found


def live_touching(
    conn: Connection, domain_id: int, keys: Sequence[str], version: int
) -> list[tuple[int, int, bytes]]:
    """(id, version, delta) of each contribution live right after `version` that touched any of
    `keys`, in id order: one statement that reads these keys' rows and then only the ledger
    rows they name (a decayed look-up of a few keys replays just those). The unary `+` keeps
    SQLite from searching the ledger's (domain, version) index instead: without statistics
    it would rather scan every version up to `version` than look the few ids up."""
    found: dict[int, tuple[int, int, bytes]] = {}
    distinct = sorted(set(keys))
    for start in range(0, len(distinct), SQLITE_IN_LIMIT):
        part = distinct[start : start + SQLITE_IN_LIMIT]
        if conn.dialect.name == "sqlite":
            mark, wanted, parameters = "?", f"IN ({','.join('?' * len(part))})", (domain_id, *part)
        else:
            mark, wanted, parameters = "%s", "= ANY(%s)", (domain_id, part)
        sql = (
            f"SELECT id, version, delta FROM contributions WHERE id IN "
            f"(SELECT contribution_id FROM decay_keys WHERE domain_id = {mark} AND obs_key {wanted}) "
            f"AND +domain_id = {mark} AND +version <= {mark} "
            f"AND (retracted_version IS NULL OR retracted_version > {mark})"
        )
        for row in conn.exec_driver_sql(sql, (*parameters, domain_id, version, version)):
            found[row[0]] = (row[0], row[1], row[2])
    return [found[i] for i in sorted(found)]


def few_live_touching(
    cursor: Any,
    sqlite: bool,
    domain_id: int,
    keys: Sequence[str],
    version: int,
    most: int,
    most_bytes: int,
) -> list[tuple[int, int, bytes]] | None:
    """`live_touching` on a DBAPI cursor, when it is small: None when the keys' rows name
    more than `most` contributions (live or not), or their live deltas are stored in more than
    `most_bytes` in all. Neither is read past those bounds, so its cost is bounded too."""
    keys = sorted(set(keys))
    if not keys or len(keys) > SQLITE_IN_LIMIT:
        return None if keys else []
    mark = "?" if sqlite else "%s"
    parameters: tuple[Any, ...]
    if sqlite:
        wanted, parameters = f"IN ({','.join('?' * len(keys))})", tuple(keys)
    else:
        wanted, parameters = "= ANY(%s)", (list(keys),)
    # Each contribution has one row per key, so among `most` x len(keys) + 1 rows there are
    # more than `most` contributions: reading no more tells whether there are.
    cursor.execute(
        f"SELECT contribution_id FROM decay_keys WHERE domain_id = {mark} AND obs_key {wanted} "
        f"LIMIT {int(most) * len(keys) + 1:d}",
        (domain_id, *parameters),
    )
    ids = sorted({int(row[0]) for row in cursor.fetchall()})
    if len(ids) > most:
        return None
    if not ids:
        return []
    cursor.execute(
        f"SELECT id, version, CASE WHEN length(delta) <= {mark} THEN delta END, length(delta) "
        f"FROM contributions WHERE id IN ({','.join([mark] * len(ids))}) AND +domain_id = {mark} "
        f"AND +version <= {mark} AND (retracted_version IS NULL OR retracted_version > {mark}) ORDER BY id",
        (most_bytes, *ids, domain_id, version, version),
    )
    rows = cursor.fetchall()
    if sum(row[3] for row in rows) > most_bytes:
        return None
    return [(row[0], row[1], row[2]) for row in rows]


def forget_domain(conn: Connection, domain_id: int) -> None:
    """Delete a domain's rows (`domains.remove`, under its lock)."""
    mark = "?" if conn.dialect.name == "sqlite" else "%s"
    conn.exec_driver_sql(f"DELETE FROM decay_keys WHERE domain_id = {mark}", (domain_id,))
