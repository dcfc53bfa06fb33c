"""Shared response helpers: fast JSON, replay headers, the error responses routes declare,
the wire models of the core's records, and the bodies of prior reads and snapshots."""

import dataclasses
import io
from typing import Any

import numpy as np
import orjson
from fastapi import Response
from pydantic import BaseModel

from .. import domains, ledger, priors, transfer
from ..schemas import ContributionList, ContributionOut, DomainList, DomainOut, ErrorOut, ImportResult

REPLAY_HEADER = "Idempotent-Replayed"


def json_response(payload: BaseModel | dict[str, Any], status_code: int = 200, **headers: str) -> Response:
    """Serialise with orjson (numpy arrays included) instead of FastAPI's generic encoder."""
    data = payload.model_dump(mode="json") if isinstance(payload, BaseModel) else payload
    return Response(
        orjson.dumps(data, option=orjson.OPT_SERIALIZE_NUMPY),
        status_code=status_code,
        media_type="application/json",
        headers=headers,
    )


def written(payload: BaseModel, replayed: bool, status_code: int = 201) -> Response:
    """A write's answer; a replay says so in a header and keeps the first answer's status."""
    return json_response(payload, status_code, **{REPLAY_HEADER: "true" if replayed else "false"})


def errors(*statuses: int) -> dict[int | str, dict[str, Any]]:
    return {status: {"model": ErrorOut} for status in statuses}


def domain_out(summary: domains.DomainSummary) -> DomainOut:
    record = summary.record
    return DomainOut(
        name=record.name,
        actions=record.actions,
        pseudocount=record.alpha0.tolist(),
        tie_policy=record.tie_policy,
        description=record.description,
        encoder=record.encoder,
        version=record.version,
        n_observations=summary.n_observations,
        n_contributions=summary.n_contributions,
        created_at=record.created_at,
    )


def domain_list(page: domains.DomainPage) -> DomainList:
    return DomainList(domains=[domain_out(summary) for summary in page.domains], next_after=page.next_after)


def contribution_out(record: ledger.ContributionRecord) -> ContributionOut:
    return ContributionOut(**dataclasses.asdict(record))


def contribution_list(page: ledger.ContributionPage) -> ContributionList:
    return ContributionList(
        contributions=[contribution_out(record) for record in page.contributions], next_after=page.next_after
    )


def import_result(imported: transfer.Imported) -> ImportResult:
    return ImportResult(**dataclasses.asdict(imported))


def priors_body(result: priors.Priors, mode: str) -> dict:
    """A prior read's answer: one row of priors per observation key asked."""
    body = {
        "domain": result.record.name,
        "version": result.record.version,
        "mode": mode,
        "actions": result.record.actions,
        "observations": result.observations,
        "priors": result.priors,
        "known": result.known,
    }
    return body if result.excluded is None else {**body, "excluded": result.excluded}


def npz_snapshot(snapshot: priors.Snapshot) -> bytes:
    """A snapshot as npz: arrays, no per-row Python objects (no pickle)."""
    arrays: dict[str, Any] = {
        "observations": np.asarray(snapshot.observations, dtype=str),
        "alpha": snapshot.alpha,
        "alpha0": snapshot.record.alpha0,
        "actions": np.asarray(snapshot.record.actions, dtype=str),
        "version": np.int64(snapshot.record.version),
        "encoder": np.asarray(snapshot.record.encoder or "", dtype=str),
    }
    if snapshot.excluded is not None:
        arrays["excluded"] = np.asarray(snapshot.excluded, dtype=np.int64)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def json_snapshot(snapshot: priors.Snapshot) -> bytes:
    """A snapshot as JSON bytes, numpy arrays serialised by orjson directly."""
    return orjson.dumps(
        {
            "domain": snapshot.record.name,
            "version": snapshot.record.version,
            "actions": snapshot.record.actions,
            "alpha0": snapshot.record.alpha0,
            "encoder": snapshot.record.encoder,
            "observations": snapshot.observations.tolist(),
            "alpha": snapshot.alpha,
            **({} if snapshot.excluded is None else {"excluded": snapshot.excluded}),
        },
        option=orjson.OPT_SERIALIZE_NUMPY,
    )
