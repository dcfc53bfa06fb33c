"""Encoded snapshots kept in process, by ETag: a version makes a snapshot immutable.

An ETag names the domain's id, the epoch of its history, its version and how it was read,
so an entry can never be served for other counts: a write, a restore or a rewrite of the
history moves the domain to a new tag and the old entry is
simply never asked for again, and falls out as newer ones arrive. The cache is bounded by
the bytes it holds (least recently used out first); a body larger than the bound is not kept.
"""

from collections import OrderedDict
from threading import Lock


class SnapshotCache:
    """Bodies by (ETag, variant): the variant names the format and how the counts were read."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self._bodies: OrderedDict[tuple[str, str], bytes] = OrderedDict()
        self._size = 0
        self._lock = Lock()  # snapshots are encoded in the thread pool

    def get(self, tag: str, variant: str) -> bytes | None:
        with self._lock:
            body = self._bodies.get((tag, variant))
            if body is not None:
                self._bodies.move_to_end((tag, variant))
            return body

    def put(self, tag: str, variant: str, body: bytes) -> None:
        if len(body) > self.max_bytes:
            return
        with self._lock:
            previous = self._bodies.pop((tag, variant), None)
            self._size += len(body) - (len(previous) if previous is not None else 0)
            self._bodies[(tag, variant)] = body
            while self._size > self.max_bytes:
                _, evicted = self._bodies.popitem(last=False)
                self._size -= len(evicted)

    @property
    def size(self) -> int:
        return self._size
