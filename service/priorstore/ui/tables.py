"""Counts tables for the dashboard, kept by the ETag of the read they answer.

A figure over a million observations needs the whole table once; loading it per page would
cost seconds. A (domain, epoch, version, filter) read never changes, so its table and
everything computed from it are kept by that read's ETag (`priors.etag`), bounded by bytes,
and only one table is loaded at a time (the dashboard's expensive lane: it never holds more
than one load's memory on top of the cache, and pages of small domains go on meanwhile).

The live view moves on with every write. Its table at a new version is the newest live table
kept for the domain's history (same id and epoch) plus the ledger's changes since, as
`history.replay` applies them: a few keys merged into the table instead of a million read
again. It then equals the counts table to rounding (see `history`), which no figure shows.
"""

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from threading import Lock
from typing import Any, TypeVar

import numpy as np
from sqlalchemy import Engine

from ..reads import history, priors
from ..reads.history import CountsTable
from ..reads.ledger_filters import LedgerFilter
from ..store import counts, domains, ledger
from ..store.db import read_transaction

#: Tables kept in process; a table larger than this is used once and not kept.
TABLE_CACHE_BYTES = 512 * 1024 * 1024
#: Summaries (histograms, top lists, diffs) kept, by count: each is a few kilobytes.
RESULT_CACHE_ENTRIES = 512
#: The most versions a kept live table is moved forward by; further behind, it is read again.
MAX_CATCH_UP = 1000

T = TypeVar("T")


@dataclass(frozen=True)
class Read:
    """A domain's counts over part of its ledger, named by the ETag the API gives that read."""

    record: domains.DomainRecord  # as of the read, version included
    table: CountsTable
    tag: str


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

    def read(self, engine: Engine, name: str, ledger_filter: LedgerFilter, every: int) -> Read:
        """The counts of `name` as `ledger_filter` reads them, from the cache when this read was made."""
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
            tag = priors.etag(record, record.version)
            ids, versions, retracted = self.result(
                ("timeline", tag), lambda: ledger.timeline(conn, record.id)
            )
            since = base.record.version
            changed = np.flatnonzero((versions > since) | (retracted > since))
            entries = [
                ledger.ContributionVersions(int(ids[i]), int(versions[i]), int(retracted[i]) or None, {})
                for i in changed
            ]
            table = history.replay(conn, base.table, entries, since, record.version)
        return Read(record, table, tag)

    def timeline(self, engine: Engine, record: domains.DomainRecord) -> tuple[np.ndarray, ...]:
        """`ledger.timeline` of the domain at `record.version`, once per version."""

        def scan() -> tuple[np.ndarray, ...]:
            with read_transaction(engine) as conn:
                return ledger.timeline(conn, record.id)

        return self.result(("timeline", priors.etag(record, record.version)), scan)

    def result(self, key: tuple[str, ...], compute: Callable[[], T]) -> T:
        """`compute()` once per key (a key names the reads it was computed from)."""
        with self._lock:
            if key in self._results:
                self._results.move_to_end(key)
                return self._results[key]
        value = compute()
        with self._lock:
            self._results[key] = value
            while len(self._results) > self.max_results:
                self._results.popitem(last=False)
        return value

    def _get(self, tag: str) -> Read | None:
        with self._lock:
            found = self._tables.get(tag)
            if found is not None:
                self._tables.move_to_end(tag)
            return found

    def _put(self, read: Read) -> None:
        size = _bytes(read)
        if size > self.max_bytes:
            return
        with self._lock:
            if read.tag in self._tables:
                return
            self._tables[read.tag] = read
            if read.tag == priors.etag(read.record, read.record.version):  # a live read
                self._live[(read.record.id, read.record.epoch)] = read.tag
            self._size += size
            while self._size > self.max_bytes:
                self._size -= _bytes(self._tables.pop(self._victim()))

    def _victim(self) -> str:
        """The least recently used table, sparing each domain's newest live one (what its
        live view moves forward from) while any other is left."""
        newest_live = set(self._live.values())
        return next((tag for tag in self._tables if tag not in newest_live), next(iter(self._tables)))


def _bytes(read: Read) -> int:
    return int(read.table.keys.nbytes + read.table.counts.nbytes)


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
        return Read(record, CountsTable(keys, found), priors.etag(record, record.version))
    past = history.read(engine, name, ledger_filter, every)
    return Read(past.record, past.table, priors.etag(past.record, past.record.version, ledger_filter))


def store_rows(
    engine: Engine, cache: TableCache, records: list[domains.DomainRecord]
) -> list[tuple[domains.DomainSummary, datetime | None]]:
    """Each domain's summary and last write (the store page's rows), kept by the ETag of the
    domain as it reads now."""
    rows = []
    with read_transaction(engine) as conn:
        for record in records:

            def row(
                record: domains.DomainRecord = record,
            ) -> tuple[domains.DomainSummary, datetime | None]:
                return domains.describe(conn, record), ledger.last_write(conn, record.id)

            rows.append(cache.result(("store row", priors.etag(record, record.version)), row))
    return rows
