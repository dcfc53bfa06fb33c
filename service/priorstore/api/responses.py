"""Shared response helpers: fast JSON, replay headers, the error responses routes declare,
the wire models of the core's records, and the bodies of prior reads and snapshots."""

import dataclasses
import io
from typing import Any

import numpy as np
from fastapi import Response
from pydantic import BaseModel

from ..ops import transfer
from ..reads import priors
from ..store import domains, ledger
from ..store.idempotency import Written
from ..store.key_arrays import key_array, padded, stored_keys
from .answers import contribution_out, domain_out, json_bytes
from .payloads import NPZ_MEDIA_TYPE
from .schemas import ContributionList, DomainList, ErrorOut, ImportResult

REPLAY_HEADER = "Idempotent-Replayed"


def json_response(payload: BaseModel | dict[str, Any], status_code: int = 200, **headers: str) -> Response:
    """Serialise with orjson (numpy arrays included) instead of FastAPI's generic encoder."""
    return Response(
        json_bytes(payload), status_code=status_code, media_type="application/json", headers=headers
    )


def written(result: Written, status_code: int = 201) -> Response:
    """A write's answer, first or replayed (then the first one's body, under the route's one
    success status); a header says which."""
    return Response(
        result.body,
        status_code=status_code,
        media_type="application/json",
        headers={REPLAY_HEADER: "true" if result.replayed else "false"},
    )


def errors(*statuses: int) -> dict[int | str, dict[str, Any]]:
    return {status: {"model": ErrorOut} for status in statuses}


def domain_list(page: domains.DomainPage) -> DomainList:
    return DomainList(domains=[domain_out(summary) for summary in page.domains], next_after=page.next_after)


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
        "observations": result.keys,
        "priors": result.priors,
        "known": result.known,
    }
    if result.excluded is not None:
        body["excluded"] = result.excluded
    if result.half_life is not None:  # an undecayed answer stays as it was before decay
        body.update(half_life=result.half_life, effective_counts=result.effective_counts)
    return body


def npz_priors(result: priors.Priors, mode: str) -> bytes:
    """`priors_body` as npz, member for member: a client reads a big answer's arrays as they
    are, where parsing the JSON of 10,000 rows took longer than the server's look-up. The
    observations come as `stored_keys` has them: one long key does not pad all the others."""
    arrays: dict[str, Any] = {
        "domain": np.asarray(result.record.name, dtype=str),
        "version": np.int64(result.record.version),
        "mode": np.asarray(mode, dtype=str),
        "actions": np.asarray(result.record.actions, dtype=str),
        **_observations(result.keys),
        "priors": result.priors,
        "known": result.known,
    }
    return _npz(arrays, result.excluded, result.half_life, result.effective_counts)


def _observations(keys: list[str]) -> dict[str, np.ndarray]:
    """An npz answer's observations as `stored_keys(key_array(keys))` has them, the fixed-width
    array made from the keys' code points at once (10,000 keys: 0.4 ms, not 0.7)."""
    lengths = np.fromiter(map(len, keys), dtype=np.int64, count=len(keys))
    width = int(lengths.max()) if keys else 0
    if width == 0 or padded(width, len(keys), int(lengths.sum())):
        return stored_keys(key_array(keys), "observations")
    text = "".join(keys).encode("utf-32-le", "surrogatepass")  # code points, as numpy keeps them
    cells = np.zeros((len(keys), width), dtype=np.uint32)
    cells[np.arange(width) < lengths[:, None]] = np.frombuffer(text, dtype=np.uint32)
    return {"observations": cells.view(f"<U{width}").reshape(len(keys))}


def priors_response(result: priors.Priors, mode: str, format: str, **headers: str) -> Response:
    """A prior read's answer in the format the request chose (`media.answer_format`)."""
    if format == "npz":
        return Response(npz_priors(result, mode), media_type=NPZ_MEDIA_TYPE, headers=headers)
    return json_response(priors_body(result, mode), 200, **headers)


def npz_snapshot(snapshot: priors.Snapshot) -> bytes:
    """A snapshot as npz: arrays, no per-row Python objects (no pickle)."""
    arrays: dict[str, Any] = {
        "observations": np.asarray(snapshot.keys, dtype=str),
        "alpha": snapshot.alpha,
        "alpha0": snapshot.record.pseudocount,
        "actions": np.asarray(snapshot.record.actions, dtype=str),
        "version": np.int64(snapshot.record.version),
        "encoder": np.asarray(snapshot.record.encoder or "", dtype=str),
    }
    return _npz(arrays, snapshot.excluded, snapshot.half_life, snapshot.effective_counts)


def _npz(arrays: dict[str, Any], excluded: Any, half_life: float | None, effective_counts: Any) -> bytes:
    """`arrays` as npz, with the members a filtered or decayed read adds (as its JSON has them)."""
    if excluded is not None:
        arrays["excluded"] = np.asarray(excluded, dtype=np.int64)
    if half_life is not None:
        arrays["half_life"] = np.float64(half_life)
        arrays["effective_counts"] = effective_counts
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def json_snapshot(snapshot: priors.Snapshot) -> bytes:
    """A snapshot as JSON bytes, numpy arrays serialised by orjson directly."""
    return json_bytes(
        {
            "domain": snapshot.record.name,
            "version": snapshot.record.version,
            "actions": snapshot.record.actions,
            "alpha0": snapshot.record.pseudocount,
            "encoder": snapshot.record.encoder,
            "observations": snapshot.keys.tolist(),
            "alpha": snapshot.alpha,
            **({} if snapshot.excluded is None else {"excluded": snapshot.excluded}),
            **(
                {}
                if snapshot.half_life is None
                else {"half_life": snapshot.half_life, "effective_counts": snapshot.effective_counts}
            ),
        }
    )
