"""Counts tables for the dashboard, kept by the ETag of the read they answer.

A figure over a million observations needs the whole table once; loading it per page would
cost seconds. A (domain, epoch, version, filter) read never changes, so its table and
everything computed from it are kept by that read's ETag (`priors.etag`), bounded by bytes,
and only one table is loaded at a time (the dashboard's expensive lane: it never holds more
than one load's memory on top of the cache, and pages of small domains go on meanwhile).

The live view moves on with every write. Its table at a new version is the newest live table
kept for the domain's history (same id and epoch) plus the ledger's changes since, as
`history.replay` applies them: a few keys merged into the table instead of a million read
again, and its summary (`summaries.LiveSummary`) moves by those keys' rows alone. It then
equals the counts table to rounding (see `history`), which no figure shows. `keeper` keeps
it moving in the background, so a page rarely does even that.

The figures of a filtered or past read (`figures`) are the live table moved the same way:
minus the contributions a filter leaves out (or only those it keeps, when fewer), or back
by the ledger between that version and now; they equal the API's replayed answers to
rounding. A version far from now is instead the checkpoint before it (decoded once, kept)
plus the ledger after it, summed as `history.read` sums them: the API's counts to the bit.
Pages that print a prior's digits (observation, map) read the history itself.
"""

import time
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, replace
from datetime import datetime
from threading import Lock
from typing import Any, TypeVar

import numpy as np
from sqlalchemy import Connection, Engine, select

from ..reads import history, priors
from ..reads.history import CountsTable
from ..reads.ledger_filters import LedgerFilter
from ..store import checkpoints, counts, domains, ledger
from ..store.db import read_transaction
from ..store.delta import Delta
from ..store.models import Count
from . import summaries
from .split_tables import SplitTable
from .summaries import Informativeness, LiveSummary, Moved, Ranking
from .tag_index import TagIndex

#: Tables kept in process; a table larger than this is used once and not kept.
TABLE_CACHE_BYTES = 512 * 1024 * 1024
#: Summaries (histograms, top lists, diffs) kept, by count: each is a few kilobytes.
RESULT_CACHE_ENTRIES = 512
#: The most versions a kept live table is moved forward by; further behind, it is read again.
MAX_CATCH_UP = 1000
#: ... and by at most this many cells, or its observations if more: past that, reading it
#: again costs less than adding every delta (a stream of big writes).
MAX_CATCH_UP_CELLS = 200_000
#: A domain a page asked about this recently is kept moving at every round of the keeper.
WATCHED_SECONDS = 600.0
#: The most contributions whose deltas a figure's read is moved by; past that, the history
#: is replayed from its checkpoints instead.
MAX_MOVED = 20_000
#: The observations a diff lists.
DIFF_TOP = 12
#: The past reads far from the live one whose diff with it the keeper computes ahead.
RECENT_PAST = 4
#: ... once no page has been drawn for this long: a diff computed ahead while a page is drawn
#: shares the CPU and the GIL with it (py-spy over six far diffs, one after the other: a third
#: of the process's busy samples were the keeper's diffs ahead, run beside the pages).
QUIET_SECONDS = 1.0
#: Count rows (observation, action) from which a domain's first load takes long enough
#: (about 0.1 s) for a page to leave it to the background (`TableCache.soon`).
BIG_LOAD_ROWS = 250_000
#: What decoding a checkpoint costs, in deltas read, per observation of the live table (a
#: 5e5-key checkpoint decodes in about the time 2e3 deltas do, one of 1e4 keys in that of a
#: few): a past read moves from the live table only when that reads fewer deltas.
CHECKPOINT_COST_PER_KEY = 1 / 250

T = TypeVar("T")


@dataclass(frozen=True)
class Read:
    """A domain's counts over part of its ledger, named by the ETag the API gives that read."""

    record: domains.DomainRecord  # as of the read, version included
    table: SplitTable
    tag: str
    summary: LiveSummary | None = None  # once a page has drawn it
    base: str | None = None  # the live read this one was moved from ...
    changed: np.ndarray | None = None  # ... and the keys in which it differs from it (sorted)


def is_plain(ledger_filter: LedgerFilter) -> bool:
    return ledger_filter.as_of is None and not ledger_filter.excludes


class TableCache:
    def __init__(self, max_bytes: int = TABLE_CACHE_BYTES, max_results: int = RESULT_CACHE_ENTRIES) -> None:
        self.max_bytes = max_bytes
        self.max_results = max_results
        self._tables: OrderedDict[str, Read] = OrderedDict()
        self._results: OrderedDict[tuple[str, ...], Any] = OrderedDict()
        self._size = 0
        self._lock = Lock()
        self._loading = Lock()
        self._live: dict[tuple[int, str], str] = {}  # (domain id, epoch) -> its newest live read's tag
        # (domain id, epoch) -> the version its timeline is as of, and the timeline
        self._timelines: dict[tuple[int, str], tuple[int, tuple[np.ndarray, ...]]] = {}
        self._tag_indexes: dict[tuple[int, str], TagIndex] = {}  # (domain id, epoch) -> its tags
        self._workers: ThreadPoolExecutor | None = None  # for `soon`, started on first use
        self._recent_past: OrderedDict[tuple[str, LedgerFilter], None] = OrderedDict()  # for `build_ahead`
        self._pending: dict[Hashable, Future[Any]] = {}
        self._running: dict[tuple[str, ...], Future[Any]] = {}  # `result`s being computed
        self._asked: dict[str, float] = {}  # domain -> when a page last asked about it
        self._drawing = 0  # pages being drawn now (`drawing`)
        self._drawn_at = -QUIET_SECONDS  # when the last one was done

    def soon(self, key: Hashable, compute: Callable[[], T], wait: float) -> T | None:
        """`compute()` in the background, waited for `wait` seconds: its value, or None while
        it runs on (a later call with the same key waits for the same run, then takes it)."""
        with self._lock:
            for done in [k for k, f in self._pending.items() if f.done() and k != key]:
                del self._pending[done]  # nobody came back for it: what it kept is kept
            if self._workers is None:
                self._workers = ThreadPoolExecutor(max_workers=2, thread_name_prefix="dashboard-load")
            future = self._pending.get(key)
            if future is None:
                future = self._pending[key] = self._workers.submit(self._drawn, compute)
        try:
            value = future.result(timeout=wait)
        except TimeoutError:
            return None
        finally:
            if future.done():
                with self._lock:
                    self._pending.pop(key, None)
        return value

    @contextmanager
    def drawing(self) -> Iterator[None]:
        """A page being drawn: the diffs computed ahead wait until none is (`quiet`)."""
        with self._lock:
            self._drawing += 1
        try:
            yield
        finally:
            with self._lock:
                self._drawing -= 1
                self._drawn_at = time.monotonic()

    def _drawn(self, compute: Callable[[], T]) -> T:
        with self.drawing():
            return compute()

    def quiet(self) -> bool:
        """Whether no page is being drawn, nor was in the last QUIET_SECONDS."""
        with self._lock:
            return self._drawing == 0 and time.monotonic() - self._drawn_at >= QUIET_SECONDS

    def close(self) -> None:
        """Let the background computations finish, and start no more."""
        with self._lock:
            workers, self._workers = self._workers, None
        if workers is not None:
            workers.shutdown(cancel_futures=True)

    @property
    def kept_bytes(self) -> int:
        """What the kept tables and their summaries hold."""
        return self._size

    def read(
        self, engine: Engine, name: str, ledger_filter: LedgerFilter, every: int, asked: bool = True
    ) -> Read:
        """The counts of `name` as `ledger_filter` reads them, from the cache when this read
        was made; `asked`: for a page (not the keeper), which `watched` remembers."""
        if asked:
            with self._lock:
                self._asked[name] = time.monotonic()
        tag = read_tag(engine, name, ledger_filter)
        found = self._get(tag)
        if found is not None:
            return found
        with self._loading:
            found = self._get(tag)
            if found is None:
                found = self._caught_up(engine, name) if is_plain(ledger_filter) else None
                found = found or load(engine, name, ledger_filter, every)
                self._put(found)
        return found

    def figures(self, engine: Engine, name: str, ledger_filter: LedgerFilter, every: int) -> Read:
        """A read whose figures are those of `read` (to rounding), moved from the kept live
        table by the deltas of only the contributions that differ between the two."""
        if is_plain(ledger_filter):
            return self.read(engine, name, ledger_filter, every)
        tag = read_tag(engine, name, ledger_filter)
        for known in (tag, "~" + tag):
            found = self._get(known)
            if found is not None:
                return found
        live = self.read(engine, name, LedgerFilter(), every)
        with self._loading:
            found = self._get("~" + tag) or self._get(tag)
            if found is None:
                found = self._moved(engine, live, ledger_filter, "~" + tag, every)
                if found is None and not ledger_filter.excludes:
                    found = self._from_checkpoint(engine, name, ledger_filter, tag, every)
                    with self._lock:  # far from the live read: its diff with it is long
                        self._recent_past[(name, ledger_filter)] = None
                        while len(self._recent_past) > RECENT_PAST:
                            self._recent_past.popitem(last=False)
                if found is None:
                    found = load(engine, name, ledger_filter, every)
                self._put(found)
        return found

    def decayed(
        self, engine: Engine, name: str, ledger_filter: LedgerFilter, every: int, half_life: float | None
    ) -> Read:
        """The API's decayed read (`history.read` with `half_life`; None: the domain's own),
        kept by its ETag, which names the half-life: a weighted replay of the whole ledger."""
        tag = priors.past_tag(engine, name, ledger_filter, half_life)
        found = self._get(tag)
        if found is None:
            with self._loading:
                found = self._get(tag)
                if found is None:
                    past = history.read(engine, name, ledger_filter, every, half_life)
                    found = Read(past.record, SplitTable.of(past.table), tag)
                    self._put(found)
        return found

    def diff(self, before: Read, after: Read) -> tuple[int, list[Moved]]:
        """How many observations moved between two reads and the DIFF_TOP that moved most,
        kept by the two reads' tags; only the keys of the contributions between them when
        both were moved from one kept read."""

        def compute() -> tuple[int, list[Moved]]:
            pseudocounts = (before.record.pseudocount, after.record.pseudocount)
            keys = differing_keys(before, after)
            if keys is None:
                return summaries.diff_of_tables(
                    before.table, pseudocounts[0], after.table, pseudocounts[1], DIFF_TOP
                )
            return summaries.diff_of_keys(
                before.table, pseudocounts[0], after.table, pseudocounts[1], keys, DIFF_TOP
            )

        return self.result(("diff", before.tag, after.tag), compute)

    def build_ahead(self, engine: Engine, every: int) -> None:
        """The diff of the newest past read a page drew against the domain's live read now,
        which its diff page compares it with by default: a diff of two distant versions
        compares every key of both (a second, for a million), so the keeper does it first,
        between pages (`quiet`)."""
        if not self.quiet():
            return  # the next round tries again
        with self._lock:
            if not self._recent_past:
                return
            (name, ledger_filter), _ = self._recent_past.popitem()
        record = domains.load(engine, name)
        if not self.is_kept(record):
            return  # no load for it: only what pages keep
        self.diff(self.figures(engine, name, ledger_filter, every), self.live(engine, name, every))

    def summary(self, read: Read) -> Informativeness:
        """The informativeness figures of a read. One moved from a kept read (its base) is
        drawn from the base's summary and ranking (computed and kept first) and the keys it
        changes alone; any other keeps its own summary, which the next version moves from."""

        def compute() -> Informativeness:
            base = self._get(read.base) if read.base is not None else None
            if base is None or read.changed is None:
                kept = self._summary_of(read)
                return summaries.figures(
                    read.table.n_observations,
                    kept.entropy_counts,
                    kept.count_counts,
                    self._ranking(read, kept),
                )
            kept = self._summary_of(base)
            pseudocount = read.record.pseudocount
            found = kept.moved_figures(
                self._ranking(base, kept), base.table, read.table, read.changed, pseudocount
            )
            if found is None:  # its keys pushed the base's ranked rows out: rank them all
                found = kept.moved(base.table, read.table, read.changed, pseudocount).informativeness(
                    read.table
                )
            return found

        return self.result(("informativeness", read.tag), compute)

    def _summary_of(self, read: Read) -> LiveSummary:
        """The read's summary, computed once and kept with it."""
        if read.summary is not None:
            return read.summary
        kept = self._get(read.tag)
        if kept is not None and kept.summary is not None:
            return kept.summary
        summary = LiveSummary.of(read.table, read.record.pseudocount)
        self._replace(replace(read, summary=summary))
        return summary

    def _ranking(self, read: Read, summary: LiveSummary) -> Ranking:
        """What a page of this read lists, and what the reads moved from it are ranked from
        (`LiveSummary.moved_figures`): the keeper computes it with the live read's summary."""
        return self.result(("ranking", read.tag), lambda: summary.ranking(read.table))

    def _moved(
        self, engine: Engine, live: Read, ledger_filter: LedgerFilter, tag: str, every: int
    ) -> Read | None:
        """`live` taken back to `ledger_filter.as_of` and without what the filter leaves out,
        or None when that would read more deltas than replaying the history does."""
        with read_transaction(engine, snapshot=True) as conn:
            record = domains.find(conn, live.record.name)
            if (record.id, record.epoch, record.version) != (
                live.record.id,
                live.record.epoch,
                live.record.version,
            ):
                return None  # written meanwhile: the next view moves the newer live table
            version = history.target_version(record, ledger_filter)
            timeline = self.timeline(engine, record)
            added, removed = between(timeline, record.version, version)
            # From the checkpoint before `version`: its decoding, and a delta at most for each
            # version after it (one contribution or retraction each).
            checkpoint_cost = CHECKPOINT_COST_PER_KEY * live.table.n_observations
            if not ledger_filter.excludes and len(added) + len(removed) > version % every + checkpoint_cost:
                return None
            if ledger_filter.excludes:
                ids, versions, retracted = timeline
                live_then = ids[(versions <= version) & ((retracted == 0) | (retracted > version))]
                keeps = self.tag_index(conn, record, int(ids[-1]) if ids.size else 0).keeps(
                    ledger_filter, live_then
                )
                kept = live_then[keeps]
                if kept.shape[0] < live_then.shape[0] - kept.shape[0]:  # summed as `history.read` sums them
                    if kept.shape[0] > MAX_MOVED:
                        return None
                    empty = SplitTable.of(CountsTable.empty(record.n_actions))
                    table, _ = _moved_table(conn, empty, kept.tolist(), [])
                    return Read(replace(record, version=version), table, tag)
                back = np.array(added, dtype=np.int64)
                left_out = np.setdiff1d(live_then[~keeps], back)
                added = back[np.isin(back, kept)].tolist()
                removed = np.union1d(np.array(removed, dtype=np.int64), left_out).tolist()
            if len(added) + len(removed) > MAX_MOVED:
                return None
            table, keys = _moved_table(conn, live.table, added, removed)
        return Read(replace(record, version=version), table, tag, base=live.tag, changed=keys)

    def _from_checkpoint(
        self, engine: Engine, name: str, ledger_filter: LedgerFilter, tag: str, every: int
    ) -> Read | None:
        """A past read as `history.read` replays it: the checkpoint before it (decoded once and
        kept, so that the versions near it move from it too) plus the ledger after it, summed
        in the same order, so its counts are the API's to the bit; None if that is far."""
        history.ensure_checkpoints(
            engine, name, history.target_version(domains.load(engine, name), ledger_filter), every
        )
        with read_transaction(engine, snapshot=True) as conn:
            record = domains.find(conn, name)
            record.check_readable()
            version = history.target_version(record, ledger_filter)
            since = checkpoints.latest_version(conn, record.id, version)
            added, removed = between(self.timeline(engine, record), since, version)
            if len(added) + len(removed) > MAX_MOVED:
                return None  # its checkpoints are not built yet: the history read builds them
            base = self._checkpoint(conn, record, since)
            if base is None:
                return None
            table, keys = _moved_table(conn, base.table, added, removed)
        return Read(replace(record, version=version), table, tag, base=base.tag, changed=keys)

    def _checkpoint(self, conn: Connection, record: domains.DomainRecord, version: int) -> Read | None:
        """The domain's checkpoint at `version` (0: the empty table) as a kept read; None if
        it is gone (the domain deleted meanwhile)."""
        tag = f"checkpoint {record.id} {record.epoch} {version}"
        found = self._get(tag)
        if found is None:
            table = CountsTable.empty(record.n_actions)
            if version:
                start = checkpoints.latest(conn, record.id, version)
                if start is None or start[0] != version:
                    return None
                table = CountsTable.from_delta(start[1], record.n_actions)
            found = Read(replace(record, version=version), SplitTable.of(table), tag)
            self._put(found)
        return found

    def tag_index(self, conn: Connection, record: domains.DomainRecord, last_id: int) -> TagIndex:
        """The domain's tag index, knowing every contribution up to `last_id` at least."""
        domain = (record.id, record.epoch)
        with self._lock:
            found = self._tag_indexes.get(domain, TagIndex.empty())
        if found.last_id < last_id or last_id == 0:
            found = found.moved(conn, record.id)
            with self._lock:
                if self._tag_indexes.get(domain, TagIndex.empty()).last_id < found.last_id:
                    self._tag_indexes[domain] = found
        return found

    def _caught_up(self, engine: Engine, name: str) -> Read | None:
        """The live read now, from the newest live table kept for this domain's history."""
        record = domains.load(engine, name)
        with self._lock:
            base = self._tables.get(self._live.get((record.id, record.epoch), ""))
        if base is None or not 0 < record.version - base.record.version <= MAX_CATCH_UP:
            return None
        with read_transaction(engine, snapshot=True) as conn:
            record = domains.find(conn, name)
            record.check_readable()
            if (record.id, record.epoch) != (base.record.id, base.record.epoch):
                return None
            since = base.record.version
            entries = ledger.changes(conn, record.id, since, record.version)
            if sum(e.n_cells for e in entries) > max(MAX_CATCH_UP_CELLS, base.table.n_observations):
                return None
            added, removed = history.between(entries, since, record.version)
            table, keys = _moved_table(conn, base.table, added, removed)
        summary = None
        if base.summary is not None:
            summary = base.summary.moved(base.table, table, keys, record.pseudocount)
        if table.needs_compaction:
            summary = summary.compacted(table) if summary is not None else None
            table = table.compacted()
        return Read(record, table, priors.etag(record, record.version), summary)

    def live(self, engine: Engine, name: str, every: int) -> Read:
        """The live read with its summary: what the keeper keeps ready for the pages."""
        read = self.read(engine, name, LedgerFilter(), every, asked=False)
        self.summary(read)
        return read

    def watched(self, name: str) -> bool:
        """Whether a page asked about this domain within the last `WATCHED_SECONDS`."""
        with self._lock:
            return time.monotonic() - self._asked.get(name, -WATCHED_SECONDS) < WATCHED_SECONDS

    def is_kept(self, record: domains.DomainRecord) -> bool:
        """Whether a live read of this domain's history is kept (at any version)."""
        with self._lock:
            return self._live.get((record.id, record.epoch), "") in self._tables

    def is_big(self, engine: Engine, record: domains.DomainRecord) -> bool:
        """`is_big`, from the domain's kept live table when there is one (its rows, no query:
        a filtered page of a kept domain asks on every view)."""
        with self._lock:
            live = self._tables.get(self._live.get((record.id, record.epoch), ""))
        if live is None:
            return is_big(engine, record)
        return live.table.n_observations * record.n_actions >= BIG_LOAD_ROWS

    def kept_live(self, record: domains.DomainRecord) -> Read | None:
        """The kept live read of this domain at exactly `record.version`, if any."""
        return self._get(priors.etag(record, record.version))

    def timeline(self, engine: Engine, record: domains.DomainRecord) -> tuple[np.ndarray, ...]:
        """`ledger.timeline` of the domain at `record.version`: the kept one moved forward by
        the ledger's changes since (new rows, new retractions), not the whole ledger again."""
        domain = (record.id, record.epoch)
        with self._lock:
            kept = self._timelines.get(domain)
        if kept is not None and kept[0] == record.version:
            return kept[1]
        with read_transaction(engine) as conn:
            if kept is not None and 0 < record.version - kept[0] <= MAX_CATCH_UP:
                found = _timeline_moved(kept[1], ledger.changes(conn, record.id, kept[0], record.version))
            else:
                found = ledger.timeline(conn, record.id)
        with self._lock:
            newest = self._timelines.get(domain)
            if newest is None or newest[0] < record.version:
                self._timelines[domain] = (record.version, found)
        return found

    def result(self, key: tuple[str, ...], compute: Callable[[], T]) -> T:
        """`compute()` once per key (a key names the reads it was computed from); a second
        caller while it runs (a page, while the keeper computes ahead) waits for that run."""
        with self._lock:
            if key in self._results:
                self._results.move_to_end(key)
                return self._results[key]
            running = self._running.get(key)
            if running is None:
                mine: Future[T] = Future()
                self._running[key] = mine
        if running is not None:
            return running.result()
        try:
            value = compute()
        except BaseException as error:
            with self._lock:
                self._running.pop(key, None)
            mine.set_exception(error)
            raise
        with self._lock:
            self._results[key] = value
            while len(self._results) > self.max_results:
                self._results.popitem(last=False)
            self._running.pop(key, None)
        mine.set_result(value)
        return value

    def _get(self, tag: str | None) -> Read | None:
        with self._lock:
            found = self._tables.get(tag) if tag is not None else None
            if found is not None:
                self._tables.move_to_end(tag)  # type: ignore[arg-type]
            return found

    def _replace(self, read: Read) -> None:
        """Keep `read` (with what was computed for it since) in place of the one of its tag."""
        with self._lock:
            previous = self._tables.pop(read.tag, None)
            if previous is not None:
                self._size -= _bytes(previous)
        self._put(read)

    def _put(self, read: Read) -> None:
        size = _bytes(read)
        if size > self.max_bytes:
            return
        with self._lock:
            if read.tag in self._tables:
                return
            self._tables[read.tag] = read
            self._size += size
            if read.tag == priors.etag(read.record, read.record.version):  # a live read
                domain = (read.record.id, read.record.epoch)
                older = self._tables.get(self._live.get(domain, ""))
                if older is not None and older.record.version < read.record.version:
                    # No page asks for a version gone by: its copy of the counts goes with it.
                    self._size -= _bytes(self._tables.pop(older.tag))
                if older is None or older.record.version < read.record.version:
                    self._live[domain] = read.tag
            while self._size > self.max_bytes:
                self._size -= _bytes(self._tables.pop(self._victim()))

    def _victim(self) -> str:
        """The least recently used table, sparing each domain's newest live one (what its
        live view moves forward from) while any other is left."""
        newest_live = set(self._live.values())
        return next((tag for tag in self._tables if tag not in newest_live), next(iter(self._tables)))


def differing_keys(before: Read, after: Read) -> np.ndarray | None:
    """The keys in which two reads can differ, when both were moved from the same live read
    (every other row is that read's, in both), else None."""

    def moved_from(read: Read) -> tuple[str, np.ndarray] | None:
        if read.base is not None and read.changed is not None:
            return read.base, read.changed
        if read.tag == priors.etag(read.record, read.record.version):
            return read.tag, np.array([], dtype=str)
        return None

    a, b = moved_from(before), moved_from(after)
    if a is None or b is None or a[0] != b[0]:
        return None
    return np.union1d(a[1], b[1])


def between(timeline: tuple[np.ndarray, ...], since: int, until: int) -> tuple[list[int], list[int]]:
    """`history.between` from the domain's timeline (as new as `until` at least), not from a
    scan of the ledger's rows: the contributions to add and to take away, either way round."""
    if until < since:
        back, forth = between(timeline, until, since)
        return forth, back
    ids, versions, retracted = timeline
    added = (versions > since) & (versions <= until) & ((retracted == 0) | (retracted > until))
    removed = (versions <= since) & (retracted > since) & (retracted <= until)
    return ids[added].tolist(), ids[removed].tolist()


def _moved_table(
    conn: Connection, table: SplitTable, added: Sequence[int], removed: Sequence[int]
) -> tuple[SplitTable, np.ndarray]:
    """`table` plus the deltas of `added` minus those of `removed`, and the keys that changed."""
    plus, minus = ledger.deltas(conn, added), ledger.deltas(conn, removed)
    return table.changed(plus, minus), _keys_of([*plus, *minus])


def _keys_of(deltas: Sequence[Delta]) -> np.ndarray:
    if not deltas:
        return np.array([], dtype=str)
    return np.unique(np.concatenate([d.keys for d in deltas]))


def _timeline_moved(
    timeline: tuple[np.ndarray, ...], entries: Sequence[ledger.ContributionVersions]
) -> tuple[np.ndarray, ...]:
    """A timeline moved forward by the ledger's changes since: new rows appended (ids only
    grow), retractions of existing rows set."""
    ids, versions, retracted = (np.array(a) for a in timeline)
    known = np.isin([e.id for e in entries], ids)
    for entry, old in zip(entries, known, strict=True):
        if old:
            retracted[np.searchsorted(ids, entry.id)] = entry.retracted_version or 0
    new = [e for e, old in zip(entries, known, strict=True) if not old]
    return (
        np.concatenate([ids, np.array([e.id for e in new], dtype=np.int64)]),
        np.concatenate([versions, np.array([e.version for e in new], dtype=np.int64)]),
        np.concatenate([retracted, np.array([e.retracted_version or 0 for e in new], dtype=np.int64)]),
    )


def _bytes(read: Read) -> int:
    summary = read.summary.nbytes if read.summary is not None else 0
    return read.table.nbytes + summary


def is_big(engine: Engine, record: domains.DomainRecord) -> bool:
    """Whether loading the domain's counts takes long (BIG_LOAD_ROWS rows or more), from the
    primary key's index: one skip over that many entries, not a count of them all."""
    c = Count.__table__.c
    with read_transaction(engine) as conn:
        past = select(c.domain_id).where(c.domain_id == record.id).offset(BIG_LOAD_ROWS - 1).limit(1)
        return conn.execute(past).first() is not None


def read_tag(engine: Engine, name: str, ledger_filter: LedgerFilter) -> str:
    """The ETag of this read, from the domain row alone (a 404, 409 or 422 comes from here)."""
    if is_plain(ledger_filter):
        return priors.current_tag(engine, name)
    return priors.past_tag(engine, name, ledger_filter)


def load(engine: Engine, name: str, ledger_filter: LedgerFilter, every: int) -> Read:
    """The table the API's snapshot of this read holds: the live counts for a plain read,
    the ledger replayed (`history.read`) for a past or filtered one."""
    if is_plain(ledger_filter):
        with read_transaction(engine) as conn:
            record = domains.find(conn, name)
            record.check_readable()
            keys, found = counts.all_counts_arrays(conn, record.id, record.n_actions)
        return Read(record, SplitTable.of(CountsTable(keys, found)), priors.etag(record, record.version))
    past = history.read(engine, name, ledger_filter, every)
    tag = priors.etag(past.record, past.record.version, ledger_filter)
    return Read(past.record, SplitTable.of(past.table), tag)


def store_rows(
    engine: Engine, cache: TableCache, records: list[domains.DomainRecord], every: int
) -> list[tuple[domains.DomainSummary, datetime | None]]:
    """Each domain's summary and last write (the store page's rows), kept by the ETag of the
    domain as it reads now."""
    rows = []
    with read_transaction(engine) as conn:
        for record in records:

            def row(
                record: domains.DomainRecord = record,
            ) -> tuple[domains.DomainSummary, datetime | None]:
                kept = cache.kept_live(record)
                if kept is None and cache.is_kept(record):  # moved forward: cheaper than a count
                    kept = cache.read(engine, record.name, LedgerFilter(), every)
                if kept is None:
                    return domains.describe(conn, record), ledger.last_write(conn, record.id)
                # The kept live table holds every observation with counts: no count over them.
                n_observations = kept.table.n_observations
                summary = domains.DomainSummary(record, n_observations, ledger.n_live(conn, record.id))
                return summary, ledger.last_write(conn, record.id)

            rows.append(cache.result(("store row", priors.etag(record, record.version)), row))
    return rows
