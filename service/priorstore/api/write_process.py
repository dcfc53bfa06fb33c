"""Big writes are parsed, counted and applied in a process of their own, not in the one that
answers reads.

In the server's process a big write holds the GIL for long stretches: orjson's parse of a
million-step JSON body is one C call of hundreds of milliseconds, and sorting its keys and
binding the counts upsert are others. The event loop, in another thread of the same process,
answered nothing meanwhile (a small read waited 627 ms behind one trajectory, and a look-up's
p99 was 10x its idle p99 under a streaming writer). A child process does the whole write with
its own interpreter and its own engine on the same database: the same transaction, the same
idempotency, the same errors (they come back pickled, details included). The server only
hands the body over and the answer back, waiting with the GIL released. Small bodies stay in
the thread pool, where their work costs less than the hand-over. The child keeps the
server's CPU priority (at `nice` 10 a loaded machine's other processes starved it: one
50,000-row write in 6 s) but runs as `SCHED_BATCH`, so its wake-ups do not preempt the reads.

The child's counters are not the server's: it runs without the workers' shared metrics
folder, and what it counted is sent back with the answer and counted here.
"""

import contextlib
import multiprocessing
import multiprocessing.connection
import os
import signal
import tempfile
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from ..errors import ServiceUnavailable
from . import freed_memory

if TYPE_CHECKING:
    from sqlalchemy import Engine

CHILD_BODY_BYTES = 256 * 1024  # bodies larger than this are written by the child
WRITE_PROCESSES = 1  # writes queue on the domain's row and SQLite's one writer anyway
BODY_FOLDER = "/dev/shm"  # a body handed to the child is a file here (memory), else in the temp folder
CHILD_ENGINES = 4  # engines a child keeps open (one per database it has written to)
IOV_MAX = 1024  # pieces one `writev` takes on Linux

T = TypeVar("T")
Counted = dict[tuple[str, tuple[tuple[str, str], ...]], float]

_lock = threading.Lock()
_pool: ProcessPoolExecutor | None = None
_busy_timeouts: dict[str, int] = {}


class BodyPieces:
    """A big write's body as the pieces it arrived in (uvloop reads up to 256 KB at a time),
    never joined in the server: joining a 1.8 MB body took fresh memory, with the GIL held, on
    the event loop that answers the reads. The thread that hands the body to the write process
    copies the pieces into its file in one `writev`, the GIL released."""

    def __init__(self, pieces: list[bytes]) -> None:
        self.pieces = pieces
        self.size = sum(map(len, pieces))

    def joined(self) -> bytes:
        return b"".join(self.pieces)


Body = bytes | BodyPieces


def run(engine: "Engine", body: Body, work: Callable[..., T], *args: Any) -> T:
    """`work(engine, body, *args)`, in the write process when the body is big and the database
    is one another process can open (not an in-memory SQLite).

    The body goes over as a file in memory (`/dev/shm` where there is one), written with the
    GIL released. Pickling it to the child's pipe held the GIL for about 100 ms a body of 35 MB."""
    size = len(body) if isinstance(body, bytes) else body.size
    if size <= CHILD_BODY_BYTES or engine.url.database in (None, "", ":memory:"):
        return work(engine, body if isinstance(body, bytes) else body.joined(), *args)
    url = engine.url.render_as_string(hide_password=False)
    handle, path = tempfile.mkstemp(
        prefix="priorstore-body-", dir=BODY_FOLDER if os.path.isdir(BODY_FOLDER) else None
    )
    try:
        try:
            _write_all(handle, [body] if isinstance(body, bytes) else body.pieces)
        finally:
            os.close(handle)
        task = _executor().submit(_in_child, url, _busy_timeout(engine), path, work, args)
        result, counted = task.result()
    except BrokenProcessPool:
        _discard_executor()
        raise ServiceUnavailable("the write process stopped during this write; retry it") from None
    finally:
        Path(path).unlink(missing_ok=True)
    _count(counted)
    return result


def _write_all(handle: int, pieces: list[bytes]) -> None:
    """`writev` until every byte is written (a write may stop short)."""
    views = [memoryview(piece) for piece in pieces if piece]
    while views:
        written = os.writev(handle, views[:IOV_MAX])
        while written and views:
            if written >= len(views[0]):
                written -= len(views.pop(0))
            else:
                views[0], written = views[0][written:], 0


def start() -> None:
    """Start the write process now, without waiting for it (once per server process)."""
    _executor().submit(os.getpid)


def stop() -> None:
    """Stop the write process, after the write it is doing: its pool's queues and locks are
    released, which a server that ends by a signal (no exit handlers) would leave behind."""
    global _pool
    with _lock:
        pool, _pool = _pool, None
    if pool is not None:
        pool.shutdown(wait=True)


def _executor() -> ProcessPoolExecutor:
    global _pool
    with _lock:
        if _pool is None:
            _pool = ProcessPoolExecutor(
                WRITE_PROCESSES, mp_context=multiprocessing.get_context("spawn"), initializer=_start_child
            )
        return _pool


def _discard_executor() -> None:
    global _pool
    with _lock:
        broken, _pool = _pool, None
    if broken is not None:
        broken.shutdown(wait=False, cancel_futures=True)


def _busy_timeout(engine: "Engine") -> int:
    """The engine's SQLite busy timeout (ms), for the child's engine; 0 for PostgreSQL."""
    key = engine.url.render_as_string(hide_password=False)
    if key not in _busy_timeouts:
        timeout = 0
        if engine.dialect.name == "sqlite":
            with engine.connect() as conn:
                timeout = int(conn.exec_driver_sql("PRAGMA busy_timeout").scalar() or 0)
        _busy_timeouts[key] = timeout
    return _busy_timeouts[key]


def _count(counted: Counted) -> None:
    from .. import metrics

    counters = {_family(c): c for c in (metrics.CONTRIBUTIONS_APPLIED, metrics.ROWS_INGESTED)}
    for (name, labels), amount in counted.items():
        counter = counters[name]
        (counter.labels(**dict(labels)) if labels else counter).inc(amount)


def _family(counter: Any) -> str:
    return next(iter(counter.collect())).name


# The child's side. Nothing heavy is imported above, so these run before the metrics exist.
def _start_child() -> None:
    os.environ.pop("PROMETHEUS_MULTIPROC_DIR", None)
    # Ctrl-C and a SIGTERM to the server's process group are the server's to handle: it
    # finishes the writes in flight (the child's among them), then stops the child.
    for stop in (signal.SIGINT, signal.SIGTERM):
        signal.signal(stop, signal.SIG_IGN)
    threading.Thread(target=_exit_with_parent, daemon=True).start()
    _yield_to_interactive_work()
    freed_memory.keep()


def _yield_to_interactive_work() -> None:
    """`SCHED_BATCH`: unlike `nice`, the child keeps its full share of the CPU (at `nice` 10 a
    loaded machine starved it), but the scheduler takes it for the batch work it is: its
    wake-ups (each new write) do not preempt the processes answering reads."""
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):  # a system without it: the default policy
            os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))


def _exit_with_parent() -> None:
    """The child holds both ends of its task pipe, so a server that dies without shutting the
    pool down (SIGKILL, a crash) never closes it: watch the parent itself. A write it was
    doing rolls back; there is no one left to answer."""
    parent = multiprocessing.parent_process()
    if parent is not None:
        multiprocessing.connection.wait([parent.sentinel])
        os._exit(0)


_engines: dict[tuple[str, int], "Engine"] = {}


def _child_engine(url: str, busy_timeout_ms: int) -> "Engine":
    from ..store.db import make_engine

    key = (url, busy_timeout_ms)
    if key not in _engines:
        if len(_engines) >= CHILD_ENGINES:
            _engines.pop(next(iter(_engines))).dispose()
        _engines[key] = make_engine(url, busy_timeout_ms or 60_000, pool_size=1)
    return _engines[key]


def _counter_values() -> Counted:
    from .. import metrics

    values: Counted = {}
    for counter in (metrics.CONTRIBUTIONS_APPLIED, metrics.ROWS_INGESTED):
        for family in counter.collect():
            for sample in family.samples:
                if sample.name.endswith("_total"):
                    values[(family.name, tuple(sorted(sample.labels.items())))] = sample.value
    return values


def _in_child(
    url: str, busy_timeout_ms: int, body_path: str, work: Callable[..., T], args: tuple[Any, ...]
) -> tuple[T, Counted]:
    body = Path(body_path).read_bytes()
    Path(body_path).unlink(missing_ok=True)  # its memory goes back as soon as it is read
    before = _counter_values()
    result = work(_child_engine(url, busy_timeout_ms), body, *args)
    after = _counter_values()
    return result, {
        key: value - before.get(key, 0.0) for key, value in after.items() if value != before.get(key)
    }
