"""Prior routes: the batched query, and what it shares with the hot GET reads of `prior_read_routes`."""

from collections.abc import Callable
from typing import Any, TypeVar

from fastapi import APIRouter, Request, Response
from sqlalchemy import Engine
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import State

from .. import history, priors
from ..db import is_sqlite
from ..inline_reads import inline_read
from ..payloads import JSON_MEDIA_TYPE, check_json_values, check_query_keys, parse_json
from ..read_lane import ReadLane
from ..schemas import MAX_FILTER_TERMS, DomainName, PriorQueryIn, PriorsOut
from ..tags import LedgerFilter, ledger_filter
from .auth import ReaderDep
from .deps import BodyDep
from .media import JSON_ONLY
from .responses import errors, json_response, priors_body

router = APIRouter(prefix="/v1/domains/{name}", tags=["priors"], responses=errors(401, 403))

T = TypeVar("T")
INLINE_KEYS = 64  # SQLite look-ups of at most this many keys run on the event loop
INLINE_BODY_BYTES = 64 * 1024  # query bodies up to this size are parsed on the event loop
QUERY_FIELDS = len(PriorQueryIn.model_fields)

#: A prior as of a version never changes: caches may keep it as long as they like.
IMMUTABLE = "max-age=31536000, immutable"


async def small_read(engine: Engine, n_keys: int, read: Callable[..., T], *args: Any) -> T:
    """Small SQLite reads answer inline: their ~40 us of work is less than a thread hand-off,
    and under load the pool's threads only fight the event loop for the GIL. PostgreSQL
    waits on the network and large queries take long, so those use the pool."""
    if n_keys <= INLINE_KEYS and is_sqlite(engine):
        return read(engine, *args, reader=inline_read)
    return await run_in_threadpool(read, engine, *args)


def plain(flt: LedgerFilter) -> bool:
    return flt.as_of is None and not flt.excludes


def past_headers(flt: LedgerFilter, tag: str | None = None) -> dict[str, str]:
    """As-of answers are immutable; a filtered one without as_of follows the domain."""
    headers = {"ETag": tag} if tag else {}
    return headers if flt.as_of is None else {**headers, "Cache-Control": IMMUTABLE}


async def answer_query(
    state: State, name: str, observations: list[str], mode: str, seed: int | None, flt: LedgerFilter
) -> Response:
    """A look-up of a few keys; a past or filtered one replays in the read lane, where
    concurrent reads of the same past (one ETag) share the replay."""
    engine: Engine = state.engine
    check_query_keys(observations, state.limits)
    if plain(flt):
        result = await small_read(engine, len(observations), priors.query, name, observations, mode, seed)
        return json_response(priors_body(result, mode))
    tag = await small_read(engine, 1, priors.past_tag, name, flt)
    every = state.settings.checkpoint_every
    lane: ReadLane = state.read_lane
    past = await lane.run(name, ("past", tag), lambda: history.read(engine, name, flt, every))
    if len(observations) <= INLINE_KEYS:
        result = priors.past_priors(past, observations, mode, seed)
    else:
        result = await run_in_threadpool(priors.past_priors, past, observations, mode, seed)
    return json_response(priors_body(result, mode), 200, **past_headers(flt))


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
async def query_priors(name: DomainName, raw: BodyDep, request: Request, _: ReaderDep) -> Response:
    # Observations, ids and tag terms, and a few fields: anything past that is refused unparsed.
    check_json_values(raw, request.app.state.limits.max_query_keys + MAX_FILTER_TERMS + QUERY_FIELDS)
    if len(raw) <= INLINE_BODY_BYTES:
        body = parse_json(PriorQueryIn, raw)
    else:  # a big body is parsed in the pool: on the event loop it stalls every other request
        body = await run_in_threadpool(parse_json, PriorQueryIn, raw)
    flt = ledger_filter(body.as_of, body.exclude, body.exclude_tag, body.only_tag)
    return await answer_query(request.app.state, name, body.observations, body.mode, body.seed, flt)
