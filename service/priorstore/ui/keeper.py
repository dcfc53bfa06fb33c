"""Keeps the dashboard's live tables up to date in the background, so a page that was viewed
once never waits on the writes made since.

Every POLL_SECONDS it reads every domain's version (one small query on its own
one-connection engine, so the API's pool and its statements never see it) and, for each
domain whose live table the dashboard keeps and that moved, moves that table, its summary,
timeline and tag index forward (a domain no page asked about in the last ten minutes only
every UNWATCHED_SECONDS; a table far behind is read again rather than moved), and builds
the checkpoints a past read replays from (a bounded batch a round, as the API's own history
reads would on their first request); last, the diff of the newest past version a page drew
far from the live one against it, which a diff page asks for next (`TableCache.build_ahead`).

In the dashboard's own process (`ops.dashboard_process`, what `priorstore serve` runs) it
also loads each domain once and keeps it moving, while the cache has room (half of it: the
rest is for what pages ask for), so that no first view waits on a load either; that
process runs on the CPU the API leaves idle. In the API's process (`UI_PROCESS=false`) it
loads by default only the domains pages asked about, since there its work shares the GIL
with the API (loading every domain eagerly doubled another tenant's p99 under thirty past
reads in `tests/system/test_history_lane.py`); `UI_PRELOAD` overrides either default.
"""

import logging
import time
from threading import Event, Thread

from sqlalchemy import Engine

from ..errors import PriorStoreError
from ..reads import history
from ..store import domains
from ..store.db import read_transaction
from .tables import TableCache

POLL_SECONDS = 0.5
#: A domain kept but not watched (`TableCache.watched`) is moved at most this often.
UNWATCHED_SECONDS = 30.0
log = logging.getLogger(__name__)


class Keeper:
    def __init__(self, engine: Engine, cache: TableCache, every: int, preload: bool = False) -> None:
        self.engine = engine
        self.cache = cache
        self.every = every
        self.preload = preload
        self._stop = Event()
        self._seen: dict[str, int] = {}
        self._moved_at: dict[str, float] = {}  # domain -> when its table was last moved
        self._thread = Thread(target=self._run, name="dashboard-keeper", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.tick()
            except Exception:  # the keeper only saves pages time; it never takes the store down
                log.exception("the dashboard's keeper failed; it tries again")
            self._stop.wait(POLL_SECONDS)

    def tick(self) -> None:
        """One round: every domain whose version moved since the last round is brought up to date."""
        with read_transaction(self.engine) as conn:
            versions = dict(domains.versions(conn))
        for name, version in sorted(versions.items(), key=lambda item: -item[1]):
            if self._stop.is_set():
                return
            if self._seen.get(name) == version:
                continue
            try:
                record = domains.load(self.engine, name)
                kept = self.cache.is_kept(record)
                if not (kept or (self.preload and self._has_room())):
                    self._seen[name] = version
                    continue
                resting = kept and self._rests(name)
                if not resting:
                    self._moved_at[name] = time.monotonic()
                    self.cache.live(self.engine, name, self.every)
                    ids, _, _ = self.cache.timeline(self.engine, record)
                    with read_transaction(self.engine) as conn:
                        self.cache.tag_index(conn, record, int(ids[-1]) if ids.size else 0)
                # A past version's figures start from the checkpoint before it, as the API's
                # history read builds them: built here, no page waits on that.
                if history.ensure_checkpoints(self.engine, name, version, self.every) or resting:
                    continue  # a bounded batch a round, the next builds on; or moved later
            except PriorStoreError:
                continue  # deleted, or importing: seen again when it moves
            self._seen[name] = version
        self._seen = {name: v for name, v in self._seen.items() if name in versions}
        self._moved_at = {name: t for name, t in self._moved_at.items() if name in versions}
        if not self._stop.is_set():
            self.cache.build_ahead(self.engine, self.every)

    def _rests(self, name: str) -> bool:
        """Whether a domain no page has asked about lately waits for its next move: a stream of
        big writes to it would otherwise keep the keeper busy for pages nobody opens."""
        if self.cache.watched(name):
            return False
        return time.monotonic() - self._moved_at.get(name, -UNWATCHED_SECONDS) < UNWATCHED_SECONDS

    def _has_room(self) -> bool:
        return self.cache.kept_bytes < self.cache.max_bytes // 2
