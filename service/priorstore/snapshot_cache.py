"""Encoded snapshots kept in process, by ETag: a version makes a snapshot immutable.

An ETag names the domain's id, creation time, version and exclusions, so an entry can never
be served for other counts: a write moves the domain to a new tag and the old entry is
simply never asked for again, and falls out as newer ones arrive. The cache is bounded by
the bytes it holds (least recently used out first); a body larger than the bound is not kept.
"""

from collections import OrderedDict
from threading import Lock


class SnapshotCache:
    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self._bodies: OrderedDict[tuple[str, str], bytes] = OrderedDict()
        self._size = 0
        self._lock = Lock()  # snapshots are encoded in the thread pool

    def get(self, tag: str, media_type: str) -> bytes | None:
        with self._lock:
            body = self._bodies.get((tag, media_type))
            if body is not None:
                self._bodies.move_to_end((tag, media_type))
            return body

    def put(self, tag: str, media_type: str, body: bytes) -> None:
        if len(body) > self.max_bytes:
            return
        with self._lock:
            previous = self._bodies.pop((tag, media_type), None)
            self._size += len(body) - (len(previous) if previous is not None else 0)
            self._bodies[(tag, media_type)] = body
            while self._size > self.max_bytes:
                _, evicted = self._bodies.popitem(last=False)
                self._size -= len(evicted)

    @property
    def size(self) -> int:
        return self._size
