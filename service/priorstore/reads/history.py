"""Priors from the ledger's history: the counts right after any version, over any subset.

The counts right after version N are the deltas of the contributions applied at or before N
minus those retracted at or before N. Replay starts from the newest checkpoint at or before
N, so it reads at most `checkpoint_every` versions of the ledger, and a filter subtracts the
excluded contributions from that (or, when it keeps fewer than it drops, sums the kept ones).

Every read, the current version included, replays in one fixed order (checkpoints are built
in one chain from version 0, deltas are summed in id order), so an answer is a function of
the ledger alone, to the last bit: a run pinned to a version reproduces exactly. The live
counts table sums in commit order instead, so it agrees to rounding (exactly for dyadic
weights and tie splits).
"""

import dataclasses
import time
from collections.abc import Sequence
from contextlib import closing
from dataclasses import dataclass

import numpy as np
from sqlalchemy import Connection, Engine
from sqlalchemy.exc import IntegrityError

from ..counting.deltas import sum_deltas
from ..errors import InvalidInput
from ..store import checkpoints, decay_keys, domains, ledger
from ..store.counts import ZERO_TOLERANCE
from ..store.db import Reader, dbapi_read, is_sqlite, read_transaction, write_transaction
from ..store.delta import Delta
from ..store.key_arrays import key_array
from . import decay, key_index
from .keyed_locks import KeyedLocks
from .ledger_filters import LedgerFilter


@dataclass(frozen=True)
class CountsTable:
    """Every observation with a non-zero count: sorted keys and a dense keys x actions matrix."""

    keys: np.ndarray
    counts: np.ndarray

    @classmethod
    def empty(cls, n_actions: int) -> "CountsTable":
        return cls(np.array([], dtype=str), np.zeros((0, n_actions)))

    @classmethod
    def from_delta(cls, delta: Delta, n_actions: int) -> "CountsTable":
        """A checkpoint's sparse cells (sorted, distinct keys) as a table."""
        counts = np.zeros((delta.keys.shape[0], n_actions))
        counts[delta.key_index, delta.action] = delta.count
        return cls(delta.keys, counts)

    def to_delta(self) -> Delta:
        rows, actions = np.nonzero(self.counts)
        return Delta(self.keys, rows.astype(np.int32), actions.astype(np.int32), self.counts[rows, actions])

    def changed(self, added: Sequence[Delta], removed: Sequence[Delta]) -> "CountsTable":
        """This table plus `added` minus `removed`: the few changed keys are merged into the
        sorted table (no re-sort of the whole), and cells back within tolerance of zero are
        dropped as the counts table drops them."""
        if not added and not removed:
            return self
        n_actions = self.counts.shape[1]
        change = sum_deltas([*added, *(d.negated() for d in removed)], n_actions)
        position = np.searchsorted(self.keys, change.keys)
        found = position < self.keys.shape[0]
        found[found] = self.keys[position[found]] == change.keys[found]
        dtype = np.result_type(self.keys.dtype, change.keys.dtype)
        keys = np.insert(self.keys.astype(dtype), position[~found], change.keys[~found])
        counts = np.insert(self.counts, position[~found], 0.0, axis=0)
        rows = np.searchsorted(keys, change.keys)[change.key_index]
        np.add.at(counts, (rows, change.action), change.count)
        touched = counts[rows]
        touched[np.abs(touched) < ZERO_TOLERANCE] = 0.0
        counts[rows] = touched
        keep = counts.any(axis=1)
        return CountsTable(keys[keep], counts[keep]) if not keep.all() else CountsTable(keys, counts)

    def lookup(self, keys: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """Counts (len(keys) x A) and which keys have any, as `counts_for_keys`."""
        return self.lookup_array(key_array(keys))

    def lookup_array(self, wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`lookup` of keys already in an array."""
        position, known = positions(self.keys, wanted)
        counts = np.zeros((wanted.shape[0], self.counts.shape[1]))
        counts[known] = self.counts[position[known]]
        return counts, known


def positions(sorted_keys: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where each wanted key is in `sorted_keys`, and whether it is there at all."""
    at = np.searchsorted(sorted_keys, wanted)
    there = at < sorted_keys.shape[0]
    there[there] = sorted_keys[at[there]] == wanted[there]
    return at, there


@dataclass(frozen=True)
class Past:
    """A domain's counts over part of its ledger; `record.version` is the version they are as of."""

    record: domains.DomainRecord
    table: CountsTable
    excluded: list[int] | None  # the contributions left out, when the filter excludes any
    half_life: float | None = None  # the table's counts decayed by it (`decay`); None: not decayed


def replay(
    conn: Connection,
    table: CountsTable,
    entries: Sequence[ledger.ContributionVersions],
    since: int,
    until: int,
) -> CountsTable:
    """From the counts right after `since` to those right after `until`."""
    added, removed = between(entries, since, until)
    return table.changed(ledger.deltas(conn, added), ledger.deltas(conn, removed))


def between(
    entries: Sequence[ledger.ContributionVersions], since: int, until: int
) -> tuple[list[int], list[int]]:
    """The contributions to add and to take away to go from right after `since` to right
    after `until` (either way round: a later `since` goes back in time)."""
    if until < since:
        removed, added = between(entries, until, since)
        return added, removed
    added = [e.id for e in entries if since < e.version and e.live_at(until)]
    removed = [
        e.id
        for e in entries
        if e.version <= since and e.retracted_version is not None and since < e.retracted_version <= until
    ]
    return added, removed


def _replayed(conn: Connection, record: domains.DomainRecord, version: int) -> CountsTable:
    """The newest checkpoint at or before `version`, replayed up to it: the ledger is read
    only for the versions after that checkpoint."""
    start = checkpoints.latest(conn, record.id, version)
    if start is None:
        since, table = 0, CountsTable.empty(record.n_actions)
    else:
        since, table = start[0], CountsTable.from_delta(start[1], record.n_actions)
    return replay(conn, table, ledger.changes(conn, record.id, since, version), since, version)


def target_version(record: domains.DomainRecord, ledger_filter: LedgerFilter) -> int:
    """The version a filtered read is as of; beyond the domain's current version is a 422."""
    if ledger_filter.as_of is None:
        return record.version
    if ledger_filter.as_of > record.version:
        raise InvalidInput(
            f"as_of {ledger_filter.as_of} is beyond the domain's current version {record.version}",
            details={"as_of": ledger_filter.as_of, "version": record.version},
        )
    return ledger_filter.as_of


def check_known(unknown: Sequence[int]) -> None:
    """Refuse an exclusion of contributions the domain does not have (a 422)."""
    if unknown:
        raise InvalidInput(
            "exclude names contributions this domain does not have", details={"unknown": list(unknown[:100])}
        )


def read(
    engine: Engine,
    domain_name: str,
    ledger_filter: LedgerFilter,
    every: int,
    half_life: float | None = decay.NO_DECAY,
    keys: Sequence[str] | None = None,
    writer: Engine | None = None,
) -> Past:
    """The counts right after `ledger_filter.as_of` (default: now) without the contributions it
    excludes, decayed by the half-life asked for (`half_life`) or the domain's (`decay`).
    `keys`: only these are wanted (a look-up), so a decayed read of a domain that records
    which contributions touched each key (`key_index`) decodes only theirs; one that does not
    yet is replayed whole, then fills in a batch of its index.
    `writer`: where missing checkpoints are stored when `engine` is a read-only replica."""
    # A decayed read sums live deltas only: it needs no checkpoints, nor the domain read twice.
    asked_to_decay = half_life is not None and half_life != decay.NO_DECAY
    if not asked_to_decay:
        with dbapi_read(engine) as cursor:  # the driver's cursor: a tenth of SQLAlchemy's cost
            loaded = domains.current_record(engine, cursor, domain_name)
        if decay.used_half_life(loaded, half_life) is None:
            ensure_checkpoints(engine, domain_name, target_version(loaded, ledger_filter), every, writer)
    with read_transaction(engine, snapshot=True) as conn:
        # Newer, or even re-created: check again (on the driver's cursor: SQLAlchemy's
        # statement was a tenth of a decayed look-up).
        with closing(conn.connection.cursor()) as cursor:
            record = domains.current_record(engine, cursor, domain_name)
        record.check_readable()
        version = target_version(record, ledger_filter)
        check_known(
            sorted(ledger_filter.exclude - ledger.present_ids(conn, record.id, list(ledger_filter.exclude)))
        )
        at_version = dataclasses.replace(record, version=version)
        used = decay.used_half_life(record, half_life)
        started = time.perf_counter()
        if used is not None:
            past = _decayed(conn, at_version, ledger_filter, used, keys)
        elif not ledger_filter.excludes:
            past = Past(at_version, _replayed(conn, record, version), None)
        else:
            past = Past(at_version, *_filtered(conn, record, ledger_filter, version))
    if used is not None and keys is not None and not record.keys_indexed:
        # As long again on its index as on the replay: the next such look-up decodes less.
        key_index.fill_if_possible(writer or engine, domain_name, time.perf_counter() - started)
    return past


def _filtered(
    conn: Connection, record: domains.DomainRecord, ledger_filter: LedgerFilter, version: int
) -> tuple[CountsTable, list[int]]:
    """The undecayed counts at `version` without the contributions the filter excludes, and those."""
    live = ledger.live_tags(conn, record.id, version)
    kept = [i for i, tags in live if ledger_filter.keeps(i, tags)]
    excluded = [i for i, tags in live if not ledger_filter.keeps(i, tags)]
    if len(kept) < len(excluded):
        return CountsTable.empty(record.n_actions).changed(ledger.deltas(conn, kept), []), excluded
    return _replayed(conn, record, version).changed([], ledger.deltas(conn, excluded)), excluded


def _decayed(
    conn: Connection,
    record: domains.DomainRecord,
    ledger_filter: LedgerFilter,
    half_life: float,
    keys: Sequence[str] | None = None,
) -> Past:
    """The weighted sum of the deltas of the contributions the filter keeps at `record.version`,
    each weighted by its age in versions. Only live deltas are summed (a retracted one is
    simply left out), so nothing cancels and no cell is dropped for coming back near zero: a
    key any kept contribution touched stays known, however small its decayed count. With
    `keys`, for a domain whose keys are indexed, only the contributions that touched them are
    decoded, and only their cells of those keys summed (with a filter, the tags of the live
    ledger are still read whole: the answer lists every exclusion)."""
    version = record.version
    wanted = None if keys is None or not record.keys_indexed else key_array(sorted(set(keys)))
    if wanted is None:
        live = [(e.id, e.version) for e in ledger.changes(conn, record.id, 0, version) if e.live_at(version)]
    else:
        touching = decay_keys.live_touching(conn, record.id, wanted.tolist(), version)
        live = [(contribution_id, applied) for contribution_id, applied, _ in touching]
    excluded: list[int] | None = None
    if ledger_filter.excludes:
        tagged = ledger.live_tags(conn, record.id, version)
        excluded = [i for i, tags in tagged if not ledger_filter.keeps(i, tags)]
        left_out = set(excluded)
        live = [entry for entry in live if entry[0] not in left_out]
    if wanted is None:
        deltas = ledger.deltas(conn, [contribution_id for contribution_id, _ in live])
    else:
        kept = {contribution_id for contribution_id, _ in live}
        deltas = [Delta.cells_from_bytes(blob, wanted) for i, _, blob in touching if i in kept]
    table = _weighted_sum(deltas, [applied for _, applied in live], version, half_life, record.n_actions)
    return Past(record, table, excluded, half_life)


def _weighted_sum(
    deltas: Sequence[Delta], applied: Sequence[int], version: int, half_life: float, n_actions: int
) -> CountsTable:
    """The deltas (in id order), each weighted by its age at `version`, summed."""
    share = decay.weights(np.array(applied, dtype=np.int64), version, half_life)
    weighted = [
        Delta(delta.keys, delta.key_index, delta.action, delta.count * weight)
        for delta, weight in zip(deltas, share, strict=True)
    ]
    return CountsTable.from_delta(sum_deltas(weighted, n_actions), n_actions)


#: A decayed look-up is answered inline (`few_deltas_look_up`) when its keys name at most
#: this many contributions and their live deltas are stored in at most INLINE_DELTA_BYTES:
#: 8 deltas of 400 to 570 keys (22 to 29 KB) took 0.5 to 0.7 ms on the event loop.
INLINE_DELTAS = 8
INLINE_DELTA_BYTES = 32 * 1024


def few_deltas_look_up(
    engine: Engine,
    domain_name: str,
    ledger_filter: LedgerFilter,
    half_life: float | None,
    keys: Sequence[str],
    reader: Reader = dbapi_read,
) -> Past | None:
    """`read`'s decayed look-up of `keys`, when it is small enough to answer without the read
    lane (on the event loop's connection, `inline_reads`): a domain whose keys are indexed,
    no exclusions, and few small deltas touching the keys. Its cost is bounded (at most
    INLINE_DELTAS deltas of INLINE_DELTA_BYTES in all are read and decoded), so a burst of
    them cannot hold up the store as unbounded replays in the lane would; the answer is the
    lane's to the bit (the same deltas, summed in the same order). None: the lane reads it."""
    with reader(engine) as cursor:
        record = domains.current_record(engine, cursor, domain_name)
        record.check_readable()
        version = target_version(record, ledger_filter)
        used = decay.used_half_life(record, half_life)
        if used is None or not record.keys_indexed or ledger_filter.excludes:
            return None
        wanted = key_array(sorted(set(keys)))
        touching = decay_keys.few_live_touching(
            cursor, is_sqlite(engine), record.id, wanted.tolist(), version, INLINE_DELTAS, INLINE_DELTA_BYTES
        )
    if touching is None:
        return None
    deltas = [Delta.cells_from_bytes(blob, wanted) for _, _, blob in touching]
    table = _weighted_sum(deltas, [applied for _, applied, _ in touching], version, used, record.n_actions)
    return Past(dataclasses.replace(record, version=version), table, None, used)


def decayed_live_table(conn: Connection, record: domains.DomainRecord) -> CountsTable:
    """The live ledger decayed by the domain's own half-life as of its version, summed from the
    deltas: what its forward-decayed counts must equal (`ops.verify`)."""
    if record.half_life is None:
        raise ValueError(f"domain {record.name!r} does not decay")
    return _decayed(conn, record, LedgerFilter(), record.half_life).table


#: Checkpoints one read builds at most: the rest of the way is replayed, and later reads
#: build on, so no single request pays for a long history at once.
BUILT_PER_READ = 16


def ensure_checkpoints(
    engine: Engine, domain_name: str, version: int, every: int, writer: Engine | None = None
) -> int:
    """Build the missing checkpoints at multiples of `every` up to `version`, each from the
    one before it, the oldest first and at most `BUILT_PER_READ` of them; returns how many
    were stored (0 too when the domain's history changed meanwhile). They are read from
    `engine` and stored through `writer` (default: the same): a replica's ledger up to a
    version is the primary's, and the primary checks the epoch as it stores them."""
    target = version // every * every
    if target == 0:
        return 0
    with _BUILDING.held((id(engine), domain_name)):  # concurrent first reads build once
        with read_transaction(engine, snapshot=True) as conn:
            record = domains.find(conn, domain_name)
            record.check_readable()  # a checkpoint only ever covers a complete ledger
            since = checkpoints.latest_version(conn, record.id, target)
            if since == target:
                return 0
            table = _replayed(conn, record, since)
            until = min(target, since + every * BUILT_PER_READ)
            entries = ledger.changes(conn, record.id, since, until)
            built = []
            for at in range(since + every, until + 1, every):
                table = replay(conn, table, entries, since, at)
                built.append((at, table.to_delta().to_bytes(narrow_keys=True)))
                since = at
        return _store_checkpoints(writer or engine, record, built)


def build_all_checkpoints(engine: Engine, domain_name: str, every: int) -> None:
    """Every checkpoint up to the domain's current version (`verify --repair`), a bounded
    batch at a time."""
    while ensure_checkpoints(engine, domain_name, domains.load(engine, domain_name).version, every):
        pass


_BUILDING = KeyedLocks()


def _store_checkpoints(
    engine: Engine, record: domains.DomainRecord, built: Sequence[tuple[int, bytes]]
) -> int:
    """Insert checkpoints of one domain, skipping any a concurrent reader stored first.

    The domain's epoch is checked under its row lock: SQLite hands a deleted domain's id out
    again, and a rewrite of its history gives a new epoch; a checkpoint must never land on
    a successor, nor on a ledger an import is filling in.
    """
    for stored, (version, counts) in enumerate(built):
        try:
            with write_transaction(engine) as conn:
                if not domains.hold_if_same(conn, record.id, record.epoch):
                    return stored
                checkpoints.insert_one(conn, record.id, version, counts)
        except IntegrityError:
            continue  # stored by a concurrent reader: the same counts
    return len(built)
