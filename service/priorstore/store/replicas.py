"""The engines reads may go to: PostgreSQL streaming replicas in turn, and the primary.

A replica is only ever a faster way to an answer the primary would give: the reads that use
one (`reads.replica_reads`) check it has replayed the version the caller needs, and a replica
that fails to answer is left out of the turn for `down_seconds`, the primary answering
meanwhile. A replica never takes a write.
"""

import itertools
import time
from collections.abc import Sequence
from threading import Lock

from sqlalchemy import Engine, create_engine

#: Seconds to wait for a replica's TCP connection before the read goes elsewhere.
CONNECT_TIMEOUT_SECONDS = 2


def replica_engine(url: str) -> Engine:
    """A pool on one replica, with a short connect timeout. Connections are not pinged on
    checkout (the primary's are): that was a second transaction per read, and a broken one
    costs only a read sent on to the primary, after which `mark_down` empties the pool."""
    return create_engine(
        url,
        pool_size=10,
        max_overflow=20,
        connect_args={"connect_timeout": CONNECT_TIMEOUT_SECONDS},
    )


class ReadEngines:
    """The primary and its replicas; `in_turn` gives the replicas that are up, rotating."""

    def __init__(self, primary: Engine, replicas: Sequence[Engine], down_seconds: float) -> None:
        self.primary = primary
        self.replicas = list(replicas)
        self.down_seconds = down_seconds
        self._down_until = {id(engine): 0.0 for engine in self.replicas}
        self._turn = itertools.count()
        self._lock = Lock()

    def in_turn(self) -> list[Engine]:
        """Every replica not marked down, starting with the next one in the rotation."""
        if not self.replicas:
            return []
        now = time.monotonic()
        start = next(self._turn) % len(self.replicas)
        order = self.replicas[start:] + self.replicas[:start]
        return [engine for engine in order if self._down_until[id(engine)] <= now]

    def mark_down(self, engine: Engine) -> None:
        """Leave this replica out for a while: it refused a connection or broke one. Its
        pooled connections go too (a restarted replica broke them all), so it comes back
        on fresh ones."""
        with self._lock:
            self._down_until[id(engine)] = time.monotonic() + self.down_seconds
        engine.dispose()

    def dispose(self) -> None:
        for engine in self.replicas:
            engine.dispose()
