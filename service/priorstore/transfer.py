"""Export a domain's ledger and import it into another store.

An export carries every contribution with its exact delta and its store-independent uid.
Importing adds the deltas of contributions whose uid the target does not have yet: counts
are commutative, so stores merge, and the same export imported twice counts once.
"""

import base64

import numpy as np
from pydantic import BaseModel, ValidationError
from sqlalchemy import Engine, insert, select

from . import counts_sql, domains, ledger
from .db import write_transaction
from .deltas import Delta, sum_deltas
from .errors import Conflict, InvalidInput
from .models import contributions
from .models import domains as domains_table
from .schemas import DomainIn, NaiveUtcDatetime, StrictModel

EXPORT_FORMAT = "priorstore-export/1"


class ExportedContribution(StrictModel):
    uid: str
    kind: str
    label: str
    weight: float
    n_rows: int
    created_at: NaiveUtcDatetime
    retracted_at: NaiveUtcDatetime | None
    delta: str  # base64 of the delta's npz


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


def _checked_delta(item: ExportedContribution, n_actions: int, max_key_length: int) -> Delta:
    """An imported delta is input like any other: its arrays must be well-formed and finite."""
    try:
        delta = Delta.from_bytes(base64.b64decode(item.delta, validate=True))
        lengths = np.char.str_len(delta.keys) if delta.keys.size else np.array([1])
        sound = (
            delta.keys.ndim == 1
            and delta.key_index.shape == delta.action.shape == delta.count.shape
            and (
                delta.key_index.size == 0
                or 0 <= delta.key_index.min() <= delta.key_index.max() < delta.keys.size
            )
            and (delta.action.size == 0 or 0 <= delta.action.min() <= delta.action.max() < n_actions)
            and bool(np.isfinite(delta.count).all())
            and 1 <= lengths.min() <= lengths.max() <= max_key_length
        )
    except Exception:  # base64, zip and numpy refusals all mean a corrupt delta
        sound = False
    if not sound:
        raise InvalidInput(f"contribution {item.uid} has a malformed delta", details={"uid": item.uid})
    return delta


def import_document(
    engine: Engine, document: ExportDocument, max_actions: int, max_key_length: int
) -> ImportResult:
    """Create the domain if needed, then add every contribution the target lacks, atomically."""
    spec = document.domain
    domains.check_actions(spec, max_actions)
    checked = [
        (item, _checked_delta(item, len(spec.actions), max_key_length)) for item in document.contributions
    ]
    with write_transaction(engine) as conn:
        exists = conn.execute(select(domains_table.c.id).where(domains_table.c.name == spec.name)).first()
        record = domains.find(conn, spec.name) if exists else domains.insert_new(conn, spec)
        domains.hold(conn, record.id)
        if record.actions != spec.actions:
            raise Conflict(
                f"domain {spec.name!r} exists here with other actions",
                details={"here": record.actions, "export": spec.actions},
            )
        present = set(
            conn.execute(select(contributions.c.uid).where(contributions.c.domain_id == record.id)).scalars()
        )
        new = [(item, delta) for item, delta in checked if item.uid not in present]
        live = [delta for item, delta in new if item.retracted_at is None]
        if live:
            counts_sql.add_delta(conn, record.id, sum_deltas(live, record.n_actions))
        version = record.version
        for item, delta in new:
            if item.retracted_at is None:
                version = domains.bump_version(conn, record.id)
            conn.execute(
                insert(contributions).values(
                    uid=item.uid,
                    domain_id=record.id,
                    kind=item.kind,
                    label=item.label,
                    weight=item.weight,
                    n_rows=item.n_rows,
                    n_cells=delta.n_cells,
                    idempotency_key=None,
                    request_digest=ledger.IMPORTED_DIGEST,
                    delta=delta.to_bytes(),
                    version=version,
                    created_at=item.created_at,
                    retracted_at=item.retracted_at,
                    retracted_version=version if item.retracted_at is not None else None,
                )
            )
    return ImportResult(
        domain=spec.name, imported=len(new), already_present=len(checked) - len(new), version=version
    )
