"""Prior routes: the batched query (the hot GET reads are `prior_read_routes`)."""

from typing import Annotated

from fastapi import APIRouter, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from ..ops.export_format import DomainName
from ..reads.decay import parse_half_life
from ..reads.ledger_filters import MAX_FILTER_TERMS, parse_ledger_filter
from ..store.models import MAX_VERSION
from .auth import ReaderDep
from .deps import BodyDep
from .media import JSON_ONLY, answer_format
from .payloads import JSON_MEDIA_TYPE, NPZ_MEDIA_TYPE, check_json_values, parse_json
from .prior_answers import answer_query
from .responses import errors
from .schemas import PriorQueryIn, PriorsOut

router = APIRouter(prefix="/v1/domains/{name}", tags=["priors"], responses=errors(401, 403))

MinVersionQuery = Annotated[
    int | None,
    Query(
        ge=0,
        le=MAX_VERSION,
        description="Answer from counts at this version or newer (the version a write of yours "
        "answered): a replica that has not replayed it leaves the read to the primary; 409 if "
        "the domain is older.",
    ),
]
INLINE_BODY_BYTES = 64 * 1024  # query bodies up to this size are parsed on the event loop
QUERY_FIELDS = len(PriorQueryIn.model_fields)


@router.post(
    "/priors/query",
    response_model=PriorsOut,
    responses={
        **errors(400, 404, 406, 409, 413, 415, 422),
        200: {
            "content": {NPZ_MEDIA_TYPE: {}},
            "description": "JSON, or with `Accept: application/x-npz` the same fields as npz members",
        },
    },
    dependencies=[JSON_ONLY],
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {JSON_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/PriorQueryIn"}}},
        }
    },
)
async def query_priors(
    name: DomainName, raw: BodyDep, request: Request, _: ReaderDep, min_version: MinVersionQuery = None
) -> Response:
    format = answer_format(request.headers.get("accept"))  # a 406 before the body is parsed
    # Observations, ids and tag terms, and a few fields: anything past that is refused unparsed.
    check_json_values(raw, request.app.state.limits.max_query_keys + MAX_FILTER_TERMS + QUERY_FIELDS)
    if len(raw) <= INLINE_BODY_BYTES:
        body = parse_json(PriorQueryIn, raw)
    else:  # a big body is parsed in the pool: on the event loop it stalls every other request
        body = await run_in_threadpool(parse_json, PriorQueryIn, raw)
    ledger_filter = parse_ledger_filter(body.as_of, body.exclude, body.exclude_tag, body.only_tag)
    half_life = parse_half_life(body.half_life)
    return await answer_query(
        request.app.state,
        name,
        body.observations,
        body.mode,
        body.seed,
        ledger_filter,
        half_life,
        min_version,
        format,
    )
