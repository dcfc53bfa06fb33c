"""Export a domain's ledger and import it into another store.

An export carries every contribution with its exact delta and its store-independent uid.
Importing adds the deltas of contributions whose uid the target does not have yet: counts
are commutative, so stores merge, and the same export imported twice counts once.
"""

import base64
import itertools
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import ijson
import numpy as np
import orjson
from pydantic import ValidationError
from sqlalchemy import Connection, Engine

from ..counting import apply
from ..counting.deltas import sum_deltas
from ..errors import Conflict, InvalidInput, NotFound
from ..settings import Limits
from ..store import domains, ledger
from ..store.db import read_transaction, write_transaction
from ..store.delta import STORED_INDEX, Delta
from ..store.key_text import unstorable_keys
from .export_format import EXPORT_FORMAT, DomainIn, ExportDocument, ExportedContribution, FeatureLayoutIn


def export_domain(engine: Engine, name: str) -> ExportDocument:
    """The domain's ledger as a document. It is built without validation: what the store
    holds is written out as it is (an import checks it), so no stored value can make an
    export fail."""
    with read_transaction(engine, snapshot=True) as conn:
        record = domains.find(conn, name)
        record.check_readable()  # a ledger an import is filling in is not a whole history
        rows = ledger.full_rows(conn, record.id)
    pseudocount = record.pseudocount.tolist()
    spec = DomainIn(
        name=record.name,
        actions=record.actions,
        pseudocount=pseudocount[0] if len(set(pseudocount)) == 1 else pseudocount,
        tie_policy=record.tie_policy,  # type: ignore[arg-type]
        description=record.description,
        encoder=record.encoder,
        half_life=record.half_life,
        # Checked when the domain was made: read back as it was given.
        features=None if record.features is None else FeatureLayoutIn.model_validate(record.features),
    )
    exported = [
        ExportedContribution.model_construct(
            uid=row.uid,
            kind=row.kind,
            label=row.label,
            weight=row.weight,
            n_rows=row.n_rows,
            created_at=row.created_at,
            retracted_at=row.retracted_at,
            delta=base64.b64encode(row.delta).decode(),
            tags=row.tags or {},
            version=row.version,
            retracted_version=row.retracted_version,
        )
        for row in rows
    ]
    return ExportDocument.model_construct(format=EXPORT_FORMAT, domain=spec, contributions=exported)


def parse_document(body: bytes) -> ExportDocument:
    try:
        document = ExportDocument.model_validate_json(body)
    except ValidationError as exc:
        raise InvalidInput(
            "the body is not a priorstore export",
            details=exc.errors(include_url=False, include_context=False, include_input=False),
        ) from None
    if document.format != EXPORT_FORMAT:
        raise InvalidInput(f"unknown export format {document.format!r}", details={"expected": EXPORT_FORMAT})
    return document


@dataclass(frozen=True)
class Imported:
    """What an import did: how many contributions it added, how many were here already, and
    the domain's version after it."""

    domain: str
    imported: int
    already_present: int
    version: int


INDEX_FIELD = f"delta.{STORED_INDEX}"  # a refusal names the member as the export stores it
IMPORT_BATCH = 1000  # contributions per transaction: other writers get the lock between batches
COUNT_SLACK = 1 + 1e-9  # a cell never gets more than weight x rows, up to rounding


class _Refused(Exception):
    def __init__(self, field: str) -> None:
        self.field = field


def _require(sound: bool, field: str) -> None:
    if not sound:
        raise _Refused(field)


def _check_shapes(delta: Delta) -> None:
    """The arrays' kinds and shapes: str keys, integer cells, float counts, all 1-D."""
    keys, key_index, action, count = delta.keys, delta.key_index, delta.action, delta.count
    _require(keys.dtype.kind in "UO" and keys.ndim == 1, "delta.keys")  # O: stored as UTF-8
    for field, column in ((INDEX_FIELD, key_index), ("delta.action", action)):
        _require(column.dtype.kind in "iu" and column.shape == count.shape and column.ndim == 1, field)
    _require(count.dtype.kind == "f" and count.ndim == 1, "delta.count")
    _require(count.size > 0 or keys.size == 0, "delta.keys")


def _check_values(delta: Delta, item: ExportedContribution, n_actions: int, max_key_length: int) -> None:
    """The invariants of a delta the store computed itself (deltas._aggregate): keys storable,
    distinct, sorted and each used; cells in range, sorted and distinct; counts finite,
    positive and at most weight x rows."""
    keys, key_index, action, count = delta.keys, delta.key_index, delta.action, delta.count
    if count.size == 0:
        return
    _require(unstorable_keys(keys, max_key_length) is None, "delta.keys")
    _require(bool((keys[1:] > keys[:-1]).all()), "delta.keys")
    _require(action.min() >= 0 and action.max() < n_actions, "delta.action")
    steps = np.diff(key_index.astype(np.int64))
    _require(key_index[0] == 0 and key_index[-1] < keys.size and bool((steps >= 0).all()), INDEX_FIELD)
    _require(key_index[-1] == keys.size - 1 and bool((steps <= 1).all()), "delta.keys")  # each key used
    cells = key_index.astype(np.int64) * n_actions + action
    _require(bool((np.diff(cells) > 0).all()), "delta.action")  # sorted, no cell twice
    _require(bool(np.isfinite(count).all() and (count > 0).all()), "delta.count")
    _require(bool(count.max() <= item.weight * item.n_rows * COUNT_SLACK), "delta.count")


def _batch_sound(
    checked: list[tuple[ExportedContribution, Delta]], n_actions: int, max_key_length: int
) -> bool:
    """`_check_values` for a whole batch in one pass over its concatenated arrays (it was 40%
    of an import one delta at a time); False sends the batch to the per-delta check, which
    names the contribution and field."""
    filled = [(item, delta) for item, delta in checked if delta.count.size]
    if not filled:
        return True
    n_keys = np.array([delta.keys.size for _, delta in filled])
    n_cells = np.array([delta.count.size for _, delta in filled])
    keys = np.concatenate([delta.keys for _, delta in filled])
    key_index = np.concatenate([delta.key_index for _, delta in filled]).astype(np.int64)
    action = np.concatenate([delta.action for _, delta in filled]).astype(np.int64)
    count = np.concatenate([delta.count for _, delta in filled]).astype(np.float64)
    first_key = np.zeros(keys.size, dtype=bool)
    first_key[np.cumsum(n_keys) - n_keys] = True
    first_cell = np.zeros(count.size, dtype=bool)
    first_cell[np.cumsum(n_cells) - n_cells] = True
    last_cell = np.roll(first_cell, -1)
    inner_steps = np.diff(key_index)[~first_cell[1:]]
    bound = np.repeat([item.weight * item.n_rows * COUNT_SLACK for item, _ in filled], n_cells)
    return bool(
        unstorable_keys(keys, max_key_length) is None
        and (keys[1:] > keys[:-1])[~first_key[1:]].all()
        and action.min() >= 0
        and action.max() < n_actions
        and (key_index[first_cell] == 0).all()
        and (key_index[last_cell] == n_keys - 1).all()
        and (inner_steps.size == 0 or (inner_steps.min() >= 0 and inner_steps.max() <= 1))
        and (np.diff(key_index * n_actions + action)[~first_cell[1:]] > 0).all()
        and np.isfinite(count).all()
        and (count > 0).all()
        and (count <= bound).all()
    )


@dataclass(frozen=True)
class _Checked:
    """A contribution that passed, with its cell count (its delta is decoded again to be
    stored: 7 us of base64, where keeping every decoded delta cost the size of the export)."""

    item: ExportedContribution
    n_cells: int

    def blob(self) -> bytes:
        return base64.b64decode(self.item.delta)


@dataclass(frozen=True)
class _Batch:
    contributions: list[_Checked]
    live: Delta  # the sum of its live deltas, computed while checking


class _History:
    """The versions an export recorded, checked as they stream by: applies in increasing
    order (an export lists contributions as they were applied), each retraction after its
    apply, no version twice. A document records them for every contribution or for none
    (an export written before they were kept). Only retraction versions are remembered, so
    memory stays bounded by the retractions, not the ledger.

    `present` is the target's ledger (uid: versions): the export is a copy of it when it
    holds each of those contributions at the same versions (`keeps`).
    """

    def __init__(self, present: Mapping[str, tuple[int, int | None]] | None = None) -> None:
        self.present = present or {}
        self.versioned = self.unversioned = self.matched = self.last = self.n_versions = 0
        self._applied = 0
        self._retractions: set[int] = set()

    def check(self, item: ExportedContribution) -> None:
        if item.version is None:
            _require(not self.versioned and item.retracted_version is None, "version")
            self.unversioned += 1
            return
        version, retracted = item.version, item.retracted_version
        _require(not self.unversioned and version > self._applied, "version")
        _require(version not in self._retractions, "version")
        _require((retracted is None) == (item.retracted_at is None), "retracted_version")
        if retracted is not None:
            _require(retracted > version and retracted not in self._retractions, "retracted_version")
            self._retractions.add(retracted)
        self._applied = version
        self.versioned += 1
        self.n_versions += 1 if retracted is None else 2
        self.last = max(self.last, retracted or version)
        self.matched += self.present.get(item.uid) == (version, retracted)

    def check_dense(self) -> None:
        """Versions are distinct (`check`), so they are 1..n exactly when the highest is n,
        as a store numbers them: an export whose versions jump is refused (a 422), so an
        import can never move a domain to a version far beyond its history."""
        if self.last != self.n_versions:
            raise InvalidInput(
                f"the export's versions are not dense: it records {self.n_versions} versions "
                f"(applies and retractions), but the highest is {self.last}",
                details={"field": "version", "versions": self.n_versions, "highest": self.last},
            )

    def keeps(self, present: Mapping[str, tuple[int, int | None]]) -> bool:
        """Whether a target whose ledger is `present` (read again, under its lock) holds
        nothing but this export's contributions, at the versions it recorded."""
        return bool(self.versioned) and present == self.present and self.matched == len(present)


def _refusal(index: int, item: ExportedContribution, field: str) -> InvalidInput:
    return InvalidInput(
        f"contribution {index} ({item.uid}) has an invalid {field}",
        details={"contribution": index, "uid": item.uid, "field": field},
    )


def _checked_batches(
    contributions: Iterable[ExportedContribution],
    n_actions: int,
    max_key_length: int,
    history: _History | None = None,
) -> Iterator[_Batch]:
    """Check contributions a batch at a time; a failure names the contribution and field."""
    history = history or _History()
    seen: set[str] = set()
    stream = iter(contributions)
    for start in itertools.count(0, IMPORT_BATCH):
        checked: list[tuple[ExportedContribution, Delta]] = []
        for index, item in enumerate(itertools.islice(stream, IMPORT_BATCH), start):
            try:
                _require(item.uid not in seen, "uid")
                seen.add(item.uid)
                history.check(item)
                try:
                    delta = Delta.from_bytes(base64.b64decode(item.delta, validate=True))
                except Exception:  # base64, zip and numpy refusals all mean a corrupt delta
                    raise _Refused("delta") from None
                _check_shapes(delta)
            except _Refused as refused:
                raise _refusal(index, item, refused.field) from None
            checked.append((item, delta))
        if not checked:
            return
        if not _batch_sound(checked, n_actions, max_key_length):
            for index, (item, delta) in enumerate(checked, start):
                try:
                    _check_values(delta, item, n_actions, max_key_length)
                except _Refused as refused:
                    raise _refusal(index, item, refused.field) from None
        live = [delta for item, delta in checked if item.retracted_at is None]
        yield _Batch([_Checked(item, delta.n_cells) for item, delta in checked], sum_deltas(live, n_actions))


def _target_domain(conn: Connection, spec: domains.DomainSpec) -> domains.DomainRecord:
    record = domains.find_or_create(conn, spec)
    domains.hold(conn, record.id)
    if record.actions != spec.actions:
        raise Conflict(
            f"domain {spec.name!r} exists here with other actions",
            details={"here": record.actions, "export": spec.actions},
        )
    if record.half_life != spec.half_life:  # its reads would not be the export's
        raise Conflict(
            f"domain {spec.name!r} exists here with another half_life",
            details={"here": record.half_life, "export": spec.half_life},
        )
    if record.features != spec.features:  # its keys would be read by another layout
        raise Conflict(
            f"domain {spec.name!r} exists here with another feature layout",
            details={"here": record.features, "export": spec.features},
        )
    return domains.find(conn, spec.name)  # the version as of this lock


def _import_batch(conn: Connection, spec: domains.DomainSpec, batch: _Batch, keep: bool) -> tuple[int, int]:
    """Add one batch's contributions the store lacks; returns (imported, version). With
    `keep`, each keeps the versions it had; otherwise they are numbered after the domain's."""
    record = _target_domain(conn, spec)
    uids = [checked.item.uid for checked in batch.contributions]
    present = ledger.present_uids(conn, record.id, uids)
    new = [checked for checked in batch.contributions if checked.item.uid not in present]
    live = batch.live
    if present:  # a part of this export is here already: sum only the rest
        live = sum_deltas(
            [Delta.from_bytes(c.blob()) for c in new if c.item.retracted_at is None], record.n_actions
        )
    version = record.version
    rows = []
    for checked in new:
        item = checked.item
        if keep:  # `_History.keeps`: every contribution has its versions
            applied, retracted = cast(int, item.version), item.retracted_version
        else:
            version += 1 if item.retracted_at is None else 0
            applied, retracted = version, version if item.retracted_at is not None else None
        rows.append(
            ledger.NewContribution(
                uid=item.uid,
                kind=item.kind,
                label=item.label,
                weight=item.weight,
                n_rows=item.n_rows,
                n_cells=checked.n_cells,
                request_digest=ledger.IMPORTED_DIGEST,
                delta=checked.blob(),
                version=applied,
                tags=item.tags,
                created_at=item.created_at,
                retracted_at=item.retracted_at,
                retracted_version=retracted,
            )
        )
    apply.apply_imported(conn, record, live, rows, None if keep else version)
    return len(new), version


def import_contributions(
    engine: Engine,
    spec: DomainIn,
    contributions: Callable[[], Iterable[ExportedContribution]],
    limits: Limits,
) -> Imported:
    """Check every contribution, then add what the target lacks in batches that each commit.

    `contributions` is read twice (once to check, once to apply), so a file can be streamed
    with memory bounded by a batch. Nothing is written unless every contribution passes. A
    batch is one transaction, so other writers take turns with a long import, and one that
    stops half-way is resumed safely by importing the same document again: the uids already
    present are skipped.

    A domain whose ledger holds nothing but this export's contributions, at the versions the
    export recorded (a new copy, or an import resumed), gets every version as the export
    has it, so the copy's past priors (`as_of`) are the original's. Into any other domain,
    contributions are numbered after its own. While such a copy fills in (or after one was
    cut off, until it is resumed) the domain is marked importing and reads of it refuse
    (`DomainRecord.check_readable`); it gets a new epoch and no checkpoint is built, so
    nothing derived from a partial ledger is ever kept or served.
    """
    domain = spec.spec()
    domains.check_actions(domain, limits.max_actions)
    n_actions, max_key_length = len(spec.actions), limits.max_key_length
    history = _History(_ledger_versions(engine, spec.name))
    total = sum(
        len(batch.contributions)
        for batch in _checked_batches(contributions(), n_actions, max_key_length, history)
    )
    history.check_dense()
    imported = 0
    with write_transaction(engine) as conn:  # the domain exists even for an empty ledger
        record = _target_domain(conn, domain)
        present = ledger.versions(conn, record.id)
        keep = history.keeps(present)
        version = max(record.version, history.last) if keep else record.version
        if keep:  # writers that come between batches number theirs after the export's
            domains.set_version(conn, record.id, version)
            if len(present) < history.versioned:  # versions up to `last` fill in: reads wait
                domains.rewrite_history(conn, record.id, importing=True)
    for batch in _checked_batches(contributions(), n_actions, max_key_length):
        with write_transaction(engine) as conn:
            added, batch_version = _import_batch(conn, domain, batch, keep)
        version = version if keep else batch_version
        imported += added
    if keep:
        with write_transaction(engine) as conn:
            domains.finish_import(conn, _target_domain(conn, domain).id)
    return Imported(domain=spec.name, imported=imported, already_present=total - imported, version=version)


def _ledger_versions(engine: Engine, name: str) -> dict[str, tuple[int, int | None]]:
    """The target domain's ledger as `_History` compares it; empty when there is no domain."""
    with read_transaction(engine) as conn:
        try:
            return ledger.versions(conn, domains.find(conn, name).id)
        except NotFound:
            return {}


def import_document(engine: Engine, document: ExportDocument, limits: Limits) -> Imported:
    return import_contributions(engine, document.domain, lambda: document.contributions, limits)


def _not_an_export(exc: ValidationError | ijson.JSONError | ValueError, where: str) -> InvalidInput:
    if isinstance(exc, ValidationError):
        problem = f"its {where} does not match the export format"
        details: object = exc.errors(include_url=False, include_context=False, include_input=False)
    else:
        problem, details = f"it is not JSON where its {where} should be", str(exc)
    return InvalidInput(f"the file is not a priorstore export: {problem}", details=details)


def _file_member(path: Path, prefix: str) -> object:
    with path.open("rb") as handle:
        try:
            return next(ijson.items(handle, prefix, use_float=True))
        except StopIteration:
            raise InvalidInput(f"the file is not a priorstore export (no `{prefix}`)") from None
        except (ijson.JSONError, ValueError) as exc:
            raise _not_an_export(exc, prefix) from None


def _has_top_level_key(path: Path, key: str) -> bool:
    with path.open("rb") as handle:
        try:
            return any(
                prefix == "" and event == "map_key" and value == key
                for prefix, event, value in ijson.parse(handle)
            )
        except (ijson.JSONError, ValueError) as exc:
            raise _not_an_export(exc, key) from None


def _file_contributions(path: Path) -> Iterator[ExportedContribution]:
    with path.open("rb") as handle:
        try:
            for index, item in enumerate(ijson.items(handle, "contributions.item", use_float=True)):
                try:  # through JSON, so the checks are exactly those of an HTTP import
                    yield ExportedContribution.model_validate_json(orjson.dumps(item))
                except ValidationError as exc:
                    raise _not_an_export(exc, f"contribution {index}") from None
        except (ijson.JSONError, ValueError) as exc:
            raise _not_an_export(exc, "contributions") from None


def import_file(engine: Engine, path: Path, limits: Limits) -> Imported:
    """`import_document` for a file, streamed: memory stays bounded by a batch, whatever its size."""
    format_ = _file_member(path, "format")
    if format_ != EXPORT_FORMAT:
        raise InvalidInput(f"unknown export format {format_!r}", details={"expected": EXPORT_FORMAT})
    try:
        spec = DomainIn.model_validate_json(orjson.dumps(_file_member(path, "domain")))
    except ValidationError as exc:
        raise _not_an_export(exc, "domain") from None
    if not _has_top_level_key(path, "contributions"):
        raise InvalidInput("the file is not a priorstore export (no `contributions`)")
    return import_contributions(engine, spec, lambda: _file_contributions(path), limits)
