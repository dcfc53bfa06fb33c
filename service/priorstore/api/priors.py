"""Prior routes: small GET look-ups, batched queries, and the snapshot a RemotePrior caches."""

import io
from collections.abc import Callable
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
from fastapi import APIRouter, Depends, Header, Query, Request, Response
from sqlalchemy import Engine
from starlette.concurrency import run_in_threadpool

from .. import priors
from ..db import is_sqlite
from ..errors import InvalidInput
from ..payloads import NPZ_MEDIA_TYPE, reject_nul
from ..schemas import DomainName, PriorMode, PriorQueryIn, PriorsOut, SnapshotOut
from .auth import ReaderDep
from .deps import EngineDep, SettingsDep, read_body
from .responses import errors, json_response

router = APIRouter(prefix="/v1/domains/{name}", tags=["priors"], responses=errors(401, 403))

T = TypeVar("T")
INLINE_KEYS = 64  # SQLite look-ups of at most this many keys run on the event loop


async def _small_read(engine: Engine, n_keys: int, read: Callable[..., T], *args: Any) -> T:
    """Small SQLite reads answer inline: their ~40 us of work is less than a thread hand-off,
    and under load the pool's threads only fight the event loop for the GIL. PostgreSQL
    waits on the network and large queries take long, so those use the pool."""
    if n_keys <= INLINE_KEYS and is_sqlite(engine):
        return read(engine, *args)
    return await run_in_threadpool(read, engine, *args)


def _priors_body(result: priors.Priors, mode: str) -> dict:
    return {
        "domain": result.record.name,
        "version": result.record.version,
        "mode": mode,
        "actions": result.record.actions,
        "observations": result.observations,
        "priors": result.values,
        "known": result.known,
    }


def _check_keys(observations: list[str], max_keys: int, max_length: int) -> None:
    if len(observations) > max_keys:
        raise InvalidInput(f"at most {max_keys} observations per query", details={"got": len(observations)})
    if any(not 1 <= len(key) <= max_length for key in observations):
        raise InvalidInput(f"observation keys must be 1..{max_length} characters long")
    reject_nul(observations)


@router.get("/priors", response_model=PriorsOut, responses=errors(404, 422))
async def get_priors(
    name: DomainName,
    request: Request,
    _: ReaderDep,
    obs: Annotated[list[str], Query(min_length=1, description="Observation keys; repeat for several.")],
    mode: PriorMode = "mean",
    seed: Annotated[int | None, Query(ge=0, lt=2**63)] = None,
) -> Response:
    # app.state in place of the engine and settings dependencies: each costs a resolution.
    settings = request.app.state.settings
    _check_keys(obs, settings.max_query_keys, settings.max_key_length)
    result = await _small_read(request.app.state.engine, len(obs), priors.query, name, obs, mode, seed)
    return json_response(_priors_body(result, mode))


@router.post(
    "/priors/query",
    response_model=PriorsOut,
    responses=errors(400, 404, 413, 422),
    dependencies=[Depends(read_body)],  # the body limit, as on every route that takes a body
)
async def query_priors(
    name: DomainName, body: PriorQueryIn, engine: EngineDep, settings: SettingsDep, _: ReaderDep
) -> Response:
    _check_keys(body.observations, settings.max_query_keys, settings.max_key_length)
    result = await _small_read(
        engine, len(body.observations), priors.query, name, body.observations, body.mode, body.seed
    )
    return json_response(_priors_body(result, body.mode))


def _npz_snapshot(snapshot: priors.Snapshot) -> bytes:
    buffer = io.BytesIO()
    np.savez(
        buffer,
        observations=np.asarray(snapshot.observations, dtype=str),
        alpha=snapshot.alpha,
        alpha0=snapshot.record.alpha0,
        actions=np.asarray(snapshot.record.actions, dtype=str),
        version=np.int64(snapshot.record.version),
        encoder=np.asarray(snapshot.record.encoder or "", dtype=str),
    )
    return buffer.getvalue()


@router.get(
    "/snapshot",
    response_model=SnapshotOut,
    responses={
        **errors(404),
        200: {"content": {NPZ_MEDIA_TYPE: {}}, "description": "JSON, or npz with format=npz"},
        304: {"description": "The snapshot has not changed since the ETag sent."},
    },
)
async def get_snapshot(
    name: DomainName,
    request: Request,
    _: ReaderDep,
    format: Literal["json", "npz"] = "json",
    if_none_match: Annotated[str | None, Header(alias="If-None-Match")] = None,
) -> Response:
    engine = request.app.state.engine  # not a dependency: each costs a resolution
    cached = [t.strip() for t in if_none_match.split(",")] if if_none_match else []
    if cached:
        tag = await _small_read(engine, 1, priors.current_tag, name)
        if tag in cached:
            return Response(status_code=304, headers={"ETag": tag})
    tag, snapshot = await run_in_threadpool(priors.snapshot, engine, name, cached)
    if snapshot is None:
        return Response(status_code=304, headers={"ETag": tag})
    if format == "npz":
        return Response(_npz_snapshot(snapshot), media_type=NPZ_MEDIA_TYPE, headers={"ETag": tag})
    body = {
        "domain": snapshot.record.name,
        "version": snapshot.record.version,
        "actions": snapshot.record.actions,
        "alpha0": snapshot.record.alpha0,
        "encoder": snapshot.record.encoder,
        "observations": snapshot.observations,
        "alpha": snapshot.alpha,
    }
    return json_response(body, ETag=tag)
