"""Prior routes: small GET look-ups, batched queries, and the snapshot a RemotePrior caches."""

import io
from collections.abc import Callable
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
import orjson
from fastapi import APIRouter, Header, Query, Request, Response
from sqlalchemy import Engine
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import QueryParams

from .. import priors
from ..db import is_sqlite
from ..errors import InvalidInput
from ..payloads import JSON_MEDIA_TYPE, NPZ_MEDIA_TYPE, parse_json, reject_unstorable
from ..schemas import MAX_FILTER_TERMS, MAX_ID, DomainName, PriorMode, PriorQueryIn, PriorsOut, SnapshotOut
from ..settings import Settings
from ..tags import LedgerFilter, ledger_filter
from .auth import ReaderDep
from .deps import BodyDep, EngineDep, SettingsDep
from .media import JSON_ONLY
from .responses import errors, json_response

router = APIRouter(prefix="/v1/domains/{name}", tags=["priors"], responses=errors(401, 403))

T = TypeVar("T")
INLINE_KEYS = 64  # SQLite look-ups of at most this many keys run on the event loop
INLINE_BODY_BYTES = 64 * 1024  # query bodies up to this size are parsed on the event loop

#: A prior as of a version never changes: caches may keep it as long as they like.
IMMUTABLE = "max-age=31536000, immutable"

HISTORY_KEYS = ("as_of", "exclude", "exclude_tag", "only_tag")
PLAIN = LedgerFilter()


def _query_parameter(name: str, schema: dict[str, Any], description: str) -> dict[str, Any]:
    return {"name": name, "in": "query", "required": False, "schema": schema, "description": description}


#: The history parameters of the GET prior routes, documented here and read by `_history`:
#: declared as FastAPI parameters they cost every look-up about 50 us of CPU, a sixth of it.
HISTORY_PARAMETERS = [
    _query_parameter(
        "as_of",
        {"type": "integer", "minimum": 0, "maximum": MAX_ID},
        "The counts right after this version (default: the current one).",
    ),
    _query_parameter(
        "exclude",
        {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": MAX_ID}},
        "Leave out these contribution ids; repeatable.",
    ),
    _query_parameter(
        "exclude_tag",
        {"type": "array", "items": {"type": "string"}},
        "Leave out contributions tagged `key:value`; repeatable (any matches).",
    ),
    _query_parameter(
        "only_tag",
        {"type": "array", "items": {"type": "string"}},
        "Only contributions tagged `key:value`; repeatable (all must match).",
    ),
]


def _id(value: str, name: str) -> int:
    if not (value.isascii() and value.isdigit()) or int(value) > MAX_ID:
        raise InvalidInput(f"{name} must be an integer in 0..{MAX_ID}", details={name: value[:40]})
    return int(value)


def _history(params: QueryParams) -> LedgerFilter:
    """The history parameters of a GET, checked as strictly as a body would be."""
    if not any(key in params for key in HISTORY_KEYS):
        return PLAIN
    as_of = params.getlist("as_of")
    if len(as_of) > 1:
        raise InvalidInput("give as_of once", details={"as_of": as_of[:10]})
    return ledger_filter(
        _id(as_of[0], "as_of") if as_of else None,
        [_id(value, "exclude") for value in params.getlist("exclude")[: MAX_FILTER_TERMS + 1]],
        params.getlist("exclude_tag"),
        params.getlist("only_tag"),
    )


async def _small_read(engine: Engine, n_keys: int, read: Callable[..., T], *args: Any) -> T:
    """Small SQLite reads answer inline: their ~40 us of work is less than a thread hand-off,
    and under load the pool's threads only fight the event loop for the GIL. PostgreSQL
    waits on the network and large queries take long, so those use the pool."""
    if n_keys <= INLINE_KEYS and is_sqlite(engine):
        return read(engine, *args)
    return await run_in_threadpool(read, engine, *args)


def _priors_body(result: priors.Priors, mode: str) -> dict:
    body = {
        "domain": result.record.name,
        "version": result.record.version,
        "mode": mode,
        "actions": result.record.actions,
        "observations": result.observations,
        "priors": result.values,
        "known": result.known,
    }
    return body if result.excluded is None else {**body, "excluded": result.excluded}


def _plain(flt: LedgerFilter) -> bool:
    return flt.as_of is None and not flt.excludes


def _past_headers(flt: LedgerFilter, tag: str | None = None) -> dict[str, str]:
    """As-of answers are immutable; a filtered one without as_of follows the domain."""
    headers = {"ETag": tag} if tag else {}
    return headers if flt.as_of is None else {**headers, "Cache-Control": IMMUTABLE}


async def _query(
    engine: Engine,
    settings: Settings,
    name: str,
    observations: list[str],
    mode: str,
    seed: int | None,
    flt: LedgerFilter,
) -> Response:
    _check_keys(observations, settings.max_query_keys, settings.max_key_length)
    if _plain(flt):
        result = await _small_read(engine, len(observations), priors.query, name, observations, mode, seed)
        return json_response(_priors_body(result, mode))
    result = await run_in_threadpool(
        priors.query_past, engine, name, observations, mode, seed, flt, settings.checkpoint_every
    )
    return json_response(_priors_body(result, mode), 200, **_past_headers(flt))


def _check_keys(observations: list[str], max_keys: int, max_length: int) -> None:
    if len(observations) > max_keys:
        raise InvalidInput(f"at most {max_keys} observations per query", details={"got": len(observations)})
    if any(not 1 <= len(key) <= max_length for key in observations):
        raise InvalidInput(f"observation keys must be 1..{max_length} characters long")
    reject_unstorable(observations)


@router.get(
    "/priors",
    response_model=PriorsOut,
    responses=errors(404, 422),
    openapi_extra={"parameters": HISTORY_PARAMETERS},
)
async def get_priors(
    name: DomainName,
    request: Request,
    _: ReaderDep,
    obs: Annotated[list[str], Query(min_length=1, description="Observation keys; repeat for several.")],
    mode: PriorMode = "mean",
    seed: Annotated[int | None, Query(ge=0, lt=2**63)] = None,
) -> Response:
    # app.state in place of the engine and settings dependencies: each costs a resolution.
    flt = _history(request.query_params)
    state = request.app.state
    return await _query(state.engine, state.settings, name, obs, mode, seed, flt)


@router.post(
    "/priors/query",
    response_model=PriorsOut,
    responses=errors(400, 404, 413, 415, 422),
    dependencies=[JSON_ONLY],
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {JSON_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/PriorQueryIn"}}},
        }
    },
)
async def query_priors(
    name: DomainName, raw: BodyDep, engine: EngineDep, settings: SettingsDep, _: ReaderDep
) -> Response:
    if len(raw) <= INLINE_BODY_BYTES:
        body = parse_json(PriorQueryIn, raw)
    else:  # a big body is parsed in the pool: on the event loop it stalls every other request
        body = await run_in_threadpool(parse_json, PriorQueryIn, raw)
    flt = ledger_filter(body.as_of, body.exclude, body.exclude_tag, body.only_tag)
    return await _query(engine, settings, name, body.observations, body.mode, body.seed, flt)


def _npz_snapshot(snapshot: priors.Snapshot) -> bytes:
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


def _json_snapshot(snapshot: priors.Snapshot) -> bytes:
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


@router.get(
    "/snapshot",
    response_model=SnapshotOut,
    responses={
        **errors(404),
        200: {"content": {NPZ_MEDIA_TYPE: {}}, "description": "JSON, or npz with format=npz"},
        304: {"description": "The snapshot has not changed since the ETag sent."},
    },
    openapi_extra={"parameters": HISTORY_PARAMETERS},
)
async def get_snapshot(
    name: DomainName,
    request: Request,
    _: ReaderDep,
    format: Literal["json", "npz"] = "json",
    if_none_match: Annotated[str | None, Header(alias="If-None-Match")] = None,
) -> Response:
    engine = request.app.state.engine  # not a dependency: each costs a resolution
    flt = _history(request.query_params)
    cached = [t.strip() for t in if_none_match.split(",")] if if_none_match else []
    if cached:
        if _plain(flt):
            tag = await _small_read(engine, 1, priors.current_tag, name)
        else:
            tag = await _small_read(engine, 1, priors.past_tag, name, flt)
        if tag in cached:
            return Response(status_code=304, headers=_past_headers(flt, tag))
    if _plain(flt):
        tag, snapshot = await run_in_threadpool(priors.snapshot, engine, name, cached)
    else:
        every = request.app.state.settings.checkpoint_every
        tag, snapshot = await run_in_threadpool(priors.snapshot_past, engine, name, cached, flt, every)
    headers = _past_headers(flt, tag)
    if snapshot is None:
        return Response(status_code=304, headers=headers)
    # Encoding a million observations takes a while: in the pool, so small reads go on.
    if format == "npz":
        body = await run_in_threadpool(_npz_snapshot, snapshot)
        return Response(body, media_type=NPZ_MEDIA_TYPE, headers=headers)
    body = await run_in_threadpool(_json_snapshot, snapshot)
    return Response(body, media_type="application/json", headers=headers)
