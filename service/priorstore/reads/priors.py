"""Priors from counts: the Dirichlet mean, a vectorised Dirichlet draw, or the raw alpha."""

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from sqlalchemy import Engine

from ..counting.dirichlet import transform
from ..store import counts, domains, ledger
from ..store.db import Reader, dbapi_read, is_sqlite, read_transaction
from . import decay, history
from .hot_tables import HotTables
from .ledger_filters import LedgerFilter


@dataclass(frozen=True)
class Priors:
    record: domains.DomainRecord  # as of the read, version included
    keys: list[str]
    priors: np.ndarray  # len(keys) x A: the mean, a draw, or alpha (the read's mode)
    known: np.ndarray
    excluded: list[int] | None = None  # with a filter that excludes: the contributions left out
    half_life: float | None = None  # a decayed read's half-life (`decay`)
    effective_counts: np.ndarray | None = None  # a decayed read's: each key's decayed counts, summed


@dataclass(frozen=True)
class Snapshot:
    record: domains.DomainRecord  # as of the read, version included
    keys: np.ndarray  # str, sorted
    alpha: np.ndarray
    excluded: list[int] | None = None
    half_life: float | None = None
    effective_counts: np.ndarray | None = None


def query(
    engine: Engine,
    domain_name: str,
    keys: list[str],
    mode: str,
    seed: int | None,
    half_life: float | None = decay.NO_DECAY,
    hot: HotTables | None = None,
    reader: Reader = dbapi_read,
) -> Priors:
    """Priors for a batch of observation keys; unseen keys get the pseudocount and known=False.
    `half_life=None` (the domain's own) or the domain's own reads its decayed counts; another
    raises `DecayedDomain`: that prior is read from the ledger (`history.read`); the default
    reads the counts undecayed, from `hot`'s table of the domain when it has one at its version."""
    with reader(engine) as cursor:
        # The version is read before the counts, so counts are never older than the version.
        record = domains.current_record(engine, cursor, domain_name)
        record.check_readable()
        used = decay.live_half_life(record, half_life)
        if used is None:
            kept = None if hot is None else hot.look_up(engine, cursor, record, keys)
            found, known = kept or counts.counts_for_keys(
                cursor, is_sqlite(engine), record.id, keys, record.n_actions
            )
            return Priors(record, keys, transform(found + record.pseudocount, mode, seed), known)
        found, known, as_of = counts.decayed_for_keys(
            cursor, is_sqlite(engine), record.id, keys, record.n_actions
        )
    if as_of is not None:  # the version the decayed counts were read at (a write may have come since)
        record = dataclasses.replace(record, version=as_of[0])
        found = decay.normalised(found, as_of[0], as_of[1], used)
    priors = transform(found + record.pseudocount, mode, seed)
    return Priors(record, keys, priors, known, None, used, found.sum(axis=1))


def current_tag(
    engine: Engine, domain_name: str, half_life: float | None = decay.NO_DECAY, reader: Reader = dbapi_read
) -> str:
    """The domain's snapshot ETag, read the cheap way: most snapshot calls are revalidations."""
    with reader(engine) as cursor:
        record = domains.current_record(engine, cursor, domain_name)
    record.check_readable()
    return etag(record, record.version, None, decay.live_half_life(record, half_life))


def snapshot(
    engine: Engine, domain_name: str, cached_tags: list[str], half_life: float | None = decay.NO_DECAY
) -> tuple[str, Snapshot | None]:
    """Every known observation's alpha, or only the ETag when the caller's copy is current;
    decayed by the domain's own half-life from its decayed counts, whose base this one
    snapshot reads with them."""
    with read_transaction(engine, snapshot=True) as conn:
        record = domains.find(conn, domain_name)
        record.check_readable()
        used = decay.live_half_life(record, half_life)
        tag = etag(record, record.version, None, used)
        if tag in cached_tags:
            return tag, None
        keys, found = counts.all_counts_arrays(conn, record.id, record.n_actions, decayed=used is not None)
        if used is None:
            return tag, Snapshot(record, keys, found + record.pseudocount)
        _, base = domains.decay_state(conn, record.id)
    found = decay.normalised(found, record.version, int(base or 0), used)
    return tag, Snapshot(record, keys, found + record.pseudocount, None, used, found.sum(axis=1))


def etag(
    record: domains.DomainRecord,
    version: int,
    ledger_filter: LedgerFilter | None = None,
    half_life: float | None = None,
) -> str:
    """Names the domain's id and the epoch of its history, so neither a deleted and
    re-created domain (SQLite hands the highest id out again) nor a restored or re-imported
    one ever matches an old tag; and, for a read of the ledger (`ledger_filter` given), how it was
    read. The live counts and the ledger replayed to the same version agree only to rounding
    (see `history`), so they are tagged apart (`.h`): one tag, one body. A decayed read adds
    its half-life (`.d<H>`)."""
    source = (
        "" if ledger_filter is None else f".x{ledger_filter.digest()}" if ledger_filter.excludes else ".h"
    )
    return f'"{record.id}.{record.epoch}.{version}{source}{decay.tag_suffix(half_life)}"'


def tag_version(tag: str) -> int | None:
    """The version an ETag of `etag` names, or None for a tag it did not make."""
    parts = tag.strip('"').split(".")
    version = parts[2] if len(parts) > 2 else ""
    return int(version) if version.isascii() and version.isdigit() and len(version) <= 18 else None


def past_priors(past: history.Past, keys: list[str], mode: str, seed: int | None) -> Priors:
    """`query` over part of the ledger (as of a version, without some contributions), from
    the counts `history.read` gave, which concurrent reads of the same past share."""
    counts, known = past.table.lookup(keys)
    priors = transform(counts + past.record.pseudocount, mode, seed)
    effective = None if past.half_life is None else counts.sum(axis=1)
    return Priors(past.record, keys, priors, known, past.excluded, past.half_life, effective)


def past_tag(
    engine: Engine,
    domain_name: str,
    ledger_filter: LedgerFilter,
    half_life: float | None = decay.NO_DECAY,
    reader: Reader = dbapi_read,
) -> str:
    """The ETag of a filtered or decayed snapshot, without computing it (for revalidation)."""
    return past_read(engine, domain_name, ledger_filter, half_life, reader=reader)[0]


def past_read(
    engine: Engine,
    domain_name: str,
    ledger_filter: LedgerFilter,
    half_life: float | None = decay.NO_DECAY,
    reached: Callable[[int], None] | None = None,
    reader: Reader = dbapi_read,
) -> tuple[str, float | None]:
    """`past_tag`, and the half-life the read decays by (None: it does not). `reached` is
    given the domain's version first (a min_version check), from the same read of its row."""
    with reader(engine) as cursor:
        record = domains.current_record(engine, cursor, domain_name)
        if reached is not None:
            reached(record.version)
        record.check_readable()
        version = history.target_version(record, ledger_filter)  # a 422 comes before any 304
        unknown = ledger.unknown_ids(cursor, is_sqlite(engine), record.id, ledger_filter.exclude)
    history.check_known(unknown)
    used = decay.used_half_life(record, half_life)
    return etag(record, version, ledger_filter, used), used


def snapshot_past(
    engine: Engine,
    domain_name: str,
    ledger_filter: LedgerFilter,
    checkpoint_every: int,
    half_life: float | None = decay.NO_DECAY,
    writer: Engine | None = None,
) -> tuple[str, Snapshot]:
    """`snapshot` over part of the ledger, decayed or not; its tag names a past that never changes."""
    past = history.read(engine, domain_name, ledger_filter, checkpoint_every, half_life, writer=writer)
    # The domain may have been re-created since the tag was first read: this one names these counts.
    tag = etag(past.record, past.record.version, ledger_filter, past.half_life)
    alpha = past.table.counts + past.record.pseudocount
    effective = None if past.half_life is None else past.table.counts.sum(axis=1)
    return tag, Snapshot(past.record, past.table.keys, alpha, past.excluded, past.half_life, effective)
