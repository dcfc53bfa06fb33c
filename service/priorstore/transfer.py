"""Export a domain's ledger and import it into another store.

An export carries every contribution with its exact delta and its store-independent uid.
Importing adds the deltas of contributions whose uid the target does not have yet: counts
are commutative, so stores merge, and the same export imported twice counts once.
"""

import base64
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, Field, StringConstraints, ValidationError
from sqlalchemy import Connection, Engine, select

from . import counts_sql, domains, ledger, payloads
from .db import write_transaction
from .deltas import Delta, sum_deltas
from .errors import Conflict, InvalidInput
from .models import contributions
from .schemas import MAX_ID, DomainIn, Label, NaiveUtcDatetime, PositiveFloat, StrictModel, Tags

EXPORT_FORMAT = "priorstore-export/1"


class ExportedContribution(StrictModel):
    uid: Annotated[str, StringConstraints(min_length=1, max_length=32, pattern=r"^[0-9A-Za-z_-]+$")]
    kind: Literal["q_function", "trajectories"]
    label: Label
    weight: PositiveFloat
    n_rows: Annotated[int, Field(ge=1, le=MAX_ID)]
    created_at: NaiveUtcDatetime
    retracted_at: NaiveUtcDatetime | None
    delta: str  # base64 of the delta's npz
    tags: Tags = Field(default_factory=dict)  # exports written before tags existed have none


class ExportDocument(StrictModel):
    format: str
    domain: DomainIn
    contributions: list[ExportedContribution]


class ImportResult(BaseModel):
    domain: str
    imported: int
    already_present: int
    version: int


def export_domain(engine: Engine, name: str) -> ExportDocument:
    with engine.connect() as conn:
        record = domains.find(conn, name)
        rows = conn.execute(
            select(contributions).where(contributions.c.domain_id == record.id).order_by(contributions.c.id)
        ).all()
    pseudocount = record.alpha0.tolist()
    spec = DomainIn(
        name=record.name,
        actions=record.actions,
        pseudocount=pseudocount[0] if len(set(pseudocount)) == 1 else pseudocount,
        tie_policy=record.tie_policy,  # type: ignore[arg-type]
        description=record.description,
        encoder=record.encoder,
    )
    exported = [
        ExportedContribution(
            uid=row.uid,
            kind=row.kind,
            label=row.label,
            weight=row.weight,
            n_rows=row.n_rows,
            created_at=row.created_at,
            retracted_at=row.retracted_at,
            delta=base64.b64encode(row.delta).decode(),
            tags=row.tags or {},
        )
        for row in rows
    ]
    return ExportDocument(format=EXPORT_FORMAT, domain=spec, contributions=exported)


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


IMPORT_BATCH = 1000  # contributions per transaction: other writers get the lock between batches
COUNT_SLACK = 1 + 1e-9  # a cell never gets more than weight x rows, up to rounding


class _Refused(Exception):
    def __init__(self, field: str) -> None:
        self.field = field


def _require(sound: bool, field: str) -> None:
    if not sound:
        raise _Refused(field)


def _check_delta(delta: Delta, item: ExportedContribution, n_actions: int, max_key_length: int) -> None:
    """The invariants of a delta the store computed itself (deltas._aggregate): str keys,
    distinct and sorted, each used; integer cells, in range, sorted and distinct; counts
    finite, positive and at most weight x rows."""
    keys, key_index, action, count = delta.keys, delta.key_index, delta.action, delta.count
    _require(keys.dtype.kind == "U" and keys.ndim == 1, "delta.keys")
    _require(payloads.unstorable_keys(keys, max_key_length) is None, "delta.keys")
    _require(bool((keys[1:] > keys[:-1]).all()), "delta.keys")
    for field, column in (("delta.key_index", key_index), ("delta.action", action)):
        _require(column.dtype.kind in "iu" and column.shape == count.shape and column.ndim == 1, field)
    _require(count.dtype.kind == "f", "delta.count")
    if count.size == 0:
        _require(keys.size == 0, "delta.keys")
        return
    _require(action.min() >= 0 and action.max() < n_actions, "delta.action")
    steps = np.diff(key_index.astype(np.int64))
    _require(key_index[0] == 0 and key_index[-1] < keys.size and bool((steps >= 0).all()), "delta.key_index")
    _require(key_index[-1] == keys.size - 1 and bool((steps <= 1).all()), "delta.keys")  # each key used
    cells = key_index.astype(np.int64) * n_actions + action
    _require(bool((np.diff(cells) > 0).all()), "delta.action")  # sorted, no cell twice
    _require(bool(np.isfinite(count).all() and (count > 0).all()), "delta.count")
    _require(bool(count.max() <= item.weight * item.n_rows * COUNT_SLACK), "delta.count")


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


def _checked_batches(document: ExportDocument, max_key_length: int) -> list[_Batch]:
    """Check every contribution before anything is written; a failure names it and the field."""
    n_actions = len(document.domain.actions)
    seen: set[str] = set()
    batches: list[_Batch] = []
    for start in range(0, len(document.contributions), IMPORT_BATCH):
        checked: list[_Checked] = []
        live: list[Delta] = []
        for index, item in enumerate(document.contributions[start : start + IMPORT_BATCH], start):
            try:
                _require(item.uid not in seen, "uid")
                seen.add(item.uid)
                try:
                    blob = base64.b64decode(item.delta, validate=True)
                    delta = Delta.from_bytes(blob)
                except Exception:  # base64, zip and numpy refusals all mean a corrupt delta
                    raise _Refused("delta") from None
                _check_delta(delta, item, n_actions, max_key_length)
            except _Refused as refused:
                raise InvalidInput(
                    f"contribution {index} ({item.uid}) has an invalid {refused.field}",
                    details={"contribution": index, "uid": item.uid, "field": refused.field},
                ) from None
            checked.append(_Checked(item, delta.n_cells))
            if item.retracted_at is None:
                live.append(delta)
        batches.append(_Batch(checked, sum_deltas(live, n_actions)))
    return batches


def _target_domain(conn: Connection, spec: DomainIn) -> domains.DomainRecord:
    record = domains.find_or_create(conn, spec)
    domains.hold(conn, record.id)
    if record.actions != spec.actions:
        raise Conflict(
            f"domain {spec.name!r} exists here with other actions",
            details={"here": record.actions, "export": spec.actions},
        )
    return domains.find(conn, spec.name)  # the version as of this lock


def _import_batch(conn: Connection, spec: DomainIn, batch: _Batch) -> tuple[int, int]:
    """Add one batch's contributions the store lacks; returns (imported, version)."""
    record = _target_domain(conn, spec)
    uids = [checked.item.uid for checked in batch.contributions]
    present = set(
        conn.execute(
            select(contributions.c.uid).where(
                contributions.c.domain_id == record.id, contributions.c.uid.in_(uids)
            )
        ).scalars()
    )
    new = [checked for checked in batch.contributions if checked.item.uid not in present]
    live = batch.live
    if present:  # a part of this export is here already: sum only the rest
        live = sum_deltas(
            [Delta.from_bytes(c.blob()) for c in new if c.item.retracted_at is None], record.n_actions
        )
    if live.n_cells:
        counts_sql.add_delta(conn, record.id, live)
    version = record.version
    rows = []
    for checked in new:
        item = checked.item
        if item.retracted_at is None:
            version += 1
        rows.append(
            ledger.NewEntry(
                uid=item.uid,
                kind=item.kind,
                label=item.label,
                weight=item.weight,
                n_rows=item.n_rows,
                n_cells=checked.n_cells,
                request_digest=ledger.IMPORTED_DIGEST,
                delta=checked.blob(),
                version=version,
                tags=item.tags,
                created_at=item.created_at,
                retracted_at=item.retracted_at,
                retracted_version=version if item.retracted_at is not None else None,
            )
        )
    if rows:
        ledger.record(conn, record.id, rows)
        domains.set_version(conn, record.id, version)
    return len(new), version


def import_document(
    engine: Engine, document: ExportDocument, max_actions: int, max_key_length: int
) -> ImportResult:
    """Check the whole document, then add what the target lacks in batches that each commit.

    Nothing is written unless every contribution passes. A batch is one transaction, so other
    writers take turns with a long import, and one that stops half-way is resumed safely by
    importing the same document again: the uids already present are skipped.
    """
    spec = document.domain
    domains.check_actions(spec, max_actions)
    batches = _checked_batches(document, max_key_length)
    imported = 0
    with write_transaction(engine) as conn:  # the domain exists even for an empty ledger
        version = _target_domain(conn, spec).version
    for batch in batches:
        with write_transaction(engine) as conn:
            added, version = _import_batch(conn, spec, batch)
        imported += added
    return ImportResult(
        domain=spec.name,
        imported=imported,
        already_present=len(document.contributions) - imported,
        version=version,
    )
