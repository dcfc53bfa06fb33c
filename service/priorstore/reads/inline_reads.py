"""The one SQLite connection the event loop reads through, for the small reads it answers inline.

Small SQLite reads run on the event loop (`small_read`, below), one at a time, so they
need one connection, not a pool: checking a connection out of SQLAlchemy's pool and
handing it back cost about as much as the look-up's two statements. The connection comes
from the engine's pool (so it has the pool's pragmas) and stays checked out until the app
stops; a read that fails discards it, and the next read takes a fresh one.
"""

import functools
import weakref
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import anyio
from sqlalchemy import Engine

from ..errors import PriorStoreError
from ..store.db import driver_errors, is_sqlite

_held: "weakref.WeakKeyDictionary[Engine, Any]" = weakref.WeakKeyDictionary()


@contextmanager
def inline_read(engine: Engine) -> Iterator[Any]:
    """A DBAPI cursor inside one read transaction, like `db.dbapi_read`, on the held connection."""
    connection = _held.get(engine)
    if connection is None:
        connection = _held[engine] = engine.raw_connection()
    try:
        with driver_errors(engine):
            cursor = connection.cursor()
            cursor.execute("BEGIN")  # one snapshot for every statement of the read
            yield cursor
    except PriorStoreError:  # the caller's mistake (an unknown domain): the connection is fine
        connection.rollback()
        raise
    except BaseException:
        release(engine)
        raise
    connection.rollback()  # a read keeps nothing


def release(engine: Engine) -> None:
    """Close the held connection (at shutdown, or after a read that failed in the database)."""
    connection = _held.pop(engine, None)
    if connection is not None:
        connection.invalidate()


T = TypeVar("T")


INLINE_KEYS = 64  # SQLite look-ups of at most this many keys run on the event loop


async def small_read(engine: Engine, n_keys: int, read: Callable[..., T], *args: Any) -> T:
    """Small SQLite reads answer inline: their ~40 us of work is less than a thread hand-off,
    and under load the pool's threads only fight the event loop for the GIL. PostgreSQL
    waits on the network and large queries take long, so those use the pool."""
    if n_keys <= INLINE_KEYS and is_sqlite(engine):
        return read(engine, *args, reader=inline_read)
    return await anyio.to_thread.run_sync(functools.partial(read, engine, *args))


def inline_only(engine: Engine, n_keys: int, read: Callable[..., T | None], *args: Any) -> T | None:
    """`read` on the event loop's connection where `small_read` would run it inline; None
    elsewhere, as from a `read` that declines because it could cost more than an inline read
    may (the caller then reads in the lane)."""
    if n_keys <= INLINE_KEYS and is_sqlite(engine):
        return read(engine, *args, reader=inline_read)
    return None
