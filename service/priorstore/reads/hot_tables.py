"""A domain's whole counts table kept in memory while its version stands, so that a look-up of
many keys is a binary search instead of a statement that probes the database once a key.

SQLite's look-up of 10,000 keys costs about 2 us a key (the query's floor,
`bench/floors.py`); a search of the keys in memory a tenth of that. A table is the counts as
one snapshot read them at version V (`counts.all_counts_arrays`), so a look-up at V reads
from it exactly what the statement would. A domain's table is loaded in the background the
second time a look-up of many keys finds none at one version. After a write, the first
look-up at the new version moves the table forward by the writes since, read from the
ledger (`overlaid_tables`: a few of them cost about what their cells do), and reloads it in
the background once the keys they touched pass a quarter of it; writes that cannot be
replayed one at a time (an import's) have the next version loaded instead. Tables are kept
least recently used first out, within `max_bytes`; a domain whose rows would take more is
not read (its size is asked first), nor asked again until its history changes.
"""

import logging
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from threading import Lock
from typing import Any

import numpy as np
from sqlalchemy import Engine

from ..store import counts, domains, ledger
from ..store.db import is_sqlite, read_transaction
from ..store.key_arrays import key_lengths
from .history import CountsTable
from .keyed_locks import KeyedLocks
from .overlaid_tables import OverlaidTable

#: Look-ups of at least this many keys read a kept table (fewer cost the database little).
MANY_KEYS = 256
#: Domains whose last miss is remembered (past it, all are forgotten: a miss more each).
MISSES_KEPT = 4096
#: The most writes, and cells of them, a look-up replays onto a kept table (past them it loads the next one).
MOST_REPLAYED_WRITES = 1000
MOST_REPLAYED_CELLS = 200_000
#: A table whose writes since it was read touched more than this share of its keys is reloaded.
MOST_CHANGED_SHARE = 0.25

log = logging.getLogger(__name__)
Domain = tuple[int, str]  # (id, epoch): a domain's history


@dataclass(frozen=True)
class _Table:
    version: int
    counts: OverlaidTable
    size: int  # bytes


class HotTables:
    """Counts tables by domain, each at one version, loaded on this process's own thread."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self._lock = Lock()
        self._tables: OrderedDict[Domain, _Table] = OrderedDict()
        self._size = 0
        self._missed: dict[Domain, int] = {}  # the version of each domain's last miss
        self._loading: set[Domain] = set()
        self._moving = KeyedLocks()  # one look-up a domain moves its table forward
        self._too_big: dict[int, str] = {}  # domain id -> the epoch whose table did not fit
        self._loader = ThreadPoolExecutor(1, thread_name_prefix="hot-tables") if max_bytes else None
        self._closed = False

    def look_up(
        self, engine: Engine, cursor: Any, record: domains.DomainRecord, keys: list[str]
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The counts of `keys` at `record.version` from the kept table, or None (the caller
        reads the database; a second miss at one version has a table loaded). `cursor` is
        the read `record` came from: the writes a kept table is moved by are read on it."""
        if self._loader is None or len(keys) < MANY_KEYS:
            return None
        domain = (record.id, record.epoch)
        with self._lock:
            table = self._tables.get(domain)
            if table is not None and table.version == record.version:
                self._tables.move_to_end(domain)
                return table.counts.lookup(keys)
        if table is not None and table.version < record.version:
            table = self._moved_forward(engine, cursor, record)
            if table is not None:
                return table.counts.lookup(keys)
        with self._lock:
            # A table that could not be moved forward has its next version loaded at once;
            # a domain with none is loaded at its second miss at one version. A table newer
            # than the read (a replica behind the primary) is kept as it is.
            kept = self._tables.get(domain)
            if kept is not None and kept.version > record.version:
                return None
            if kept is None and self._missed.get(domain) != record.version:
                if len(self._missed) >= MISSES_KEPT:
                    self._missed.clear()
                self._missed[domain] = record.version
            elif self._may_load(domain):
                self._start_load(engine, record.name, domain)
        return None

    def _moved_forward(self, engine: Engine, cursor: Any, record: domains.DomainRecord) -> _Table | None:
        """The kept table moved to `record.version` by the writes since its own (one look-up
        replays them; the others at that version wait for it), or None if they cannot be."""
        domain = (record.id, record.epoch)
        with self._moving.held(domain):
            with self._lock:
                table = self._tables.get(domain)
            if table is None or table.version >= record.version:
                return table if table is not None and table.version == record.version else None
            if record.version - table.version > MOST_REPLAYED_WRITES:
                return None
            sqlite = is_sqlite(engine)
            found = ledger.steps(
                cursor, sqlite, record.id, table.version, record.version, MOST_REPLAYED_CELLS
            )
            if found is None:
                return None
            deltas = ledger.deltas_on(cursor, sqlite, sorted({step.contribution_id for step in found}))
            overlaid = table.counts.moved([(deltas[step.contribution_id], step.sign) for step in found])
            moved = _Table(record.version, overlaid, _bytes(overlaid.base) + _bytes(overlaid.changed))
            self._keep(domain, moved)
            if overlaid.n_changed > MOST_CHANGED_SHARE * overlaid.base.keys.shape[0]:
                with self._lock:
                    if self._may_load(domain):
                        self._start_load(engine, record.name, domain)
            return moved

    def _start_load(self, engine: Engine, name: str, domain: Domain) -> None:
        """Under the lock: load the domain's table at its version then, in the background."""
        assert self._loader is not None
        self._loading.add(domain)
        self._loader.submit(self._load, engine, name, domain)

    def _may_load(self, domain: Domain) -> bool:
        """Under the lock: not closed, not loading it already, and not known to be too big."""
        return not (self._closed or domain in self._loading or self._too_big.get(domain[0]) == domain[1])

    def version_kept(self, record: domains.DomainRecord) -> int | None:
        """The version of the domain's kept table, if one is kept."""
        with self._lock:
            table = self._tables.get((record.id, record.epoch))
            return None if table is None else table.version

    def close(self) -> None:
        """Stop loading: a load under way ends first (it holds a connection of the engine)."""
        with self._lock:
            self._closed = True
        if self._loader is not None:
            self._loader.shutdown(wait=True, cancel_futures=True)

    def _load(self, engine: Engine, name: str, domain: Domain) -> None:
        try:
            with read_transaction(engine, snapshot=True) as conn:  # the version and its counts
                record = domains.find(conn, name)
                if (record.id, record.epoch) != domain or record.importing:
                    return
                if counts.rows_bytes(conn, record.id) > self.max_bytes:  # never read whole
                    with self._lock:
                        self._too_big[record.id] = record.epoch
                    return
                loaded = CountsTable(*counts.all_counts_arrays(conn, record.id, record.n_actions))
            self._keep(domain, _Table(record.version, OverlaidTable.of(loaded), _bytes(loaded)))
        except Exception:  # a table only saves time: the look-ups read the database meanwhile
            log.exception("loading the counts of domain %r into memory failed", name)
        finally:
            with self._lock:
                self._loading.discard(domain)

    def _keep(self, domain: Domain, table: _Table) -> None:
        with self._lock:
            if table.size > self.max_bytes:
                self._too_big[domain[0]] = domain[1]
                return
            previous = self._tables.get(domain)
            if previous is not None:
                if previous.version > table.version:
                    return  # a look-up moved it past what this load read
                del self._tables[domain]
                self._size -= previous.size
            self._tables[domain] = table
            self._size += table.size
            while self._size > self.max_bytes:
                self._size -= self._tables.popitem(last=False)[1].size


def _bytes(table: CountsTable) -> int:
    """What a table holds: object keys count their strings too (about 50 bytes and one a character)."""
    keys = table.keys
    strings = int(key_lengths(keys).sum()) + 50 * keys.size if keys.dtype.kind == "O" else 0
    return int(keys.nbytes + table.counts.nbytes) + strings
