"""Engine construction: SQLite gets WAL and explicit transactions, PostgreSQL is used as is."""

import sqlite3
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event
from sqlalchemy.exc import DBAPIError

WRITE_OPTION = "priorstore_write"
DISCARDED_SQLITE_ERRORS = ("SQLITE_READONLY", "SQLITE_CANTOPEN")


def is_sqlite(engine: Engine) -> bool:
    return engine.dialect.name == "sqlite"


def make_engine(database_url: str, busy_timeout_ms: int = 60_000, pool_size: int | None = None) -> Engine:
    """Build the engine; for SQLite, writers take the lock up front with BEGIN IMMEDIATE.
    `pool_size` gives a small engine a fixed pool of its own (the key look-ups')."""
    pool = {} if pool_size is None else {"pool_size": pool_size, "max_overflow": 0}
    if database_url.startswith("sqlite"):
        return _sqlite_engine(database_url, busy_timeout_ms, **pool)
    return create_engine(database_url, pool_pre_ping=True, **({"pool_size": 10, "max_overflow": 20} | pool))


def ensure_sqlite_directory(database_url: str) -> None:
    """SQLite creates the file but not its folder (./data/ on a fresh checkout)."""
    path = database_url.split("///", 1)[1] if "///" in database_url else ""
    if database_url.startswith("sqlite") and path and path != ":memory:":
        Path(path).parent.mkdir(parents=True, exist_ok=True)


def _sqlite_engine(
    database_url: str, busy_timeout_ms: int, pool_size: int = 8, max_overflow: int = 16
) -> Engine:
    ensure_sqlite_directory(database_url)
    engine = create_engine(
        database_url,
        connect_args={"timeout": busy_timeout_ms / 1000, "check_same_thread": False},
        pool_size=pool_size,
        max_overflow=max_overflow,
    )

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        # Hand transaction control to SQLAlchemy's begin event below.
        dbapi_conn.isolation_level = None
        cursor = dbapi_conn.cursor()
        _use_wal(cursor, busy_timeout_ms / 1000)
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.close()

    @event.listens_for(engine, "handle_error")
    def _discard_read_only(context: Any) -> None:
        # A connection opened while the file or its folder was read-only stays read-only after
        # they are writable again: treat it like a lost connection, so the pool replaces it
        # (and the rest of the pool) instead of failing writes until a restart.
        error = context.original_exception
        if getattr(error, "sqlite_errorname", "").startswith(DISCARDED_SQLITE_ERRORS):
            context.is_disconnect = True

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Connection) -> None:
        immediate = conn.get_execution_options().get(WRITE_OPTION, False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine


@contextmanager
def write_transaction(engine: Engine) -> Iterator[Connection]:
    """A transaction that writes: on SQLite it holds the write lock from its first statement."""
    with engine.connect().execution_options(**{WRITE_OPTION: True}) as conn, conn.begin():
        yield conn


#: Where a small read gets its DBAPI cursor: the pool (`dbapi_read`), or the event loop's
#: own connection (`reads.inline_reads.inline_read`).
Reader = Callable[[Engine], AbstractContextManager[Any]]


@contextmanager
def dbapi_read(engine: Engine) -> Iterator[Any]:
    """A pooled DBAPI cursor inside one read transaction, for the hot small reads.

    SQLAlchemy's per-statement work (~0.2 ms) was most of a one-key look-up; the driver's own
    cursor does the same two statements in ~30 us. Parameters are `?` on SQLite, `%s` on psycopg.
    A connection that failed in the database is discarded, not handed back to the pool.
    """
    with driver_errors(engine):  # a refused connection is the database's unavailability too
        connection = engine.raw_connection()
    try:
        with driver_errors(engine):
            cursor = connection.cursor()
            if is_sqlite(engine):
                cursor.execute("BEGIN")  # one snapshot for both statements
            yield cursor
    except DBAPIError:
        connection.invalidate()
        raise
    except BaseException:
        connection.rollback()
        connection.close()
        raise
    connection.rollback()  # a read keeps nothing
    connection.close()  # back to the pool


@contextmanager
def driver_errors(engine: Engine) -> Iterator[None]:
    """Raise the driver's own errors as SQLAlchemy's (an OperationalError stays one), so a
    read on a raw cursor fails like every other: 503 when the database is unavailable."""
    driver_error = engine.dialect.loaded_dbapi.Error
    try:
        yield
    except driver_error as exc:
        raise DBAPIError.instance(None, None, exc, driver_error) from exc


@contextmanager
def read_transaction(engine: Engine, *, snapshot: bool = False) -> Iterator[Connection]:
    """A read transaction; `snapshot` makes every statement see one state on PostgreSQL too.

    SQLite transactions always read one snapshot; PostgreSQL's default READ COMMITTED does
    not, so checks that compare two tables ask for REPEATABLE READ.
    """
    with engine.connect() as conn:
        if snapshot and not is_sqlite(engine):
            conn = conn.execution_options(isolation_level="REPEATABLE READ")
        with conn.begin():
            yield conn


def _use_wal(cursor: Any, timeout_seconds: float) -> None:
    """Put the file in WAL mode, once: it stays so. Two connections opening a new file at once
    (the app's pool and the dashboard's keeper) may both try, and the loser's switch fails at
    once, "database is locked", since SQLite does not wait to upgrade a lock it holds; it
    tries again until the winner's switch shows."""
    if cursor.execute("PRAGMA journal_mode").fetchone()[0] == "wal":
        return
    deadline = time.monotonic() + timeout_seconds
    while True:
        try:
            cursor.execute("PRAGMA journal_mode=WAL")  # an in-memory store answers "memory"
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or time.monotonic() > deadline:
                raise
            time.sleep(0.01)
