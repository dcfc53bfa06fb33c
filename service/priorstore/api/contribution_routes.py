"""Contribution routes: submit Q-functions and trajectories, list the ledger, retract."""

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from ..counting.deltas import MAX_AMOUNT
from ..errors import InvalidInput
from ..ops.export_format import DomainName, Label
from ..reads import contributions, ledger_filters
from ..store.models import MAX_ID
from . import writes
from .auth import ReaderDep, WriterDep
from .deps import EngineDep, IdempotencyKeyDep, LimitsDep, WriteBodyDep
from .media import JSON_ONLY
from .payloads import JSON_MEDIA_TYPE, NPZ_MEDIA_TYPE, require_media_type
from .responses import contribution_list, errors, json_response, written
from .schemas import ContributionList, ContributionOut, QFunctionIn, TrajectoriesIn

router = APIRouter(prefix="/v1/domains/{name}", tags=["contributions"], responses=errors(401, 403))


def _body_doc(model: type, npz: bool) -> dict[str, Any]:
    """Both media types of a raw-body route; the app registers the JSON models' schemas."""
    content: dict[str, Any] = {
        JSON_MEDIA_TYPE: {"schema": {"$ref": f"#/components/schemas/{model.__name__}"}}
    }
    if npz:
        content[NPZ_MEDIA_TYPE] = {
            "schema": {"type": "string", "format": "binary"},
            "description": "arrays `obs` (str, S) and `q` (float, S x A), "
            "or `keys` (str, K), `obs_index` (int, S) and `q`; no pickle",
        }
    return {"requestBody": {"required": True, "content": content}}


@router.post(
    "/q-functions",
    status_code=201,
    response_model=ContributionOut,
    responses=errors(404, 409, 413, 415, 422),
    openapi_extra=_body_doc(QFunctionIn, npz=True),
)
async def submit_q_function(
    name: DomainName,
    request: Request,
    body: WriteBodyDep,
    engine: EngineDep,
    limits: LimitsDep,
    idempotency_key: IdempotencyKeyDep,
    _: WriterDep,
    weight: Annotated[
        float, Query(gt=0, le=MAX_AMOUNT, allow_inf_nan=False, description="npz bodies only")
    ] = 1.0,
    label: Annotated[Label, Query(description="npz bodies only")] = "",
    tag: Annotated[list[str], Query(description="npz bodies only: `key:value`, repeatable")] = [],  # noqa: B006
) -> Response:
    media = require_media_type(request.headers.get("content-type"), (JSON_MEDIA_TYPE, NPZ_MEDIA_TYPE))
    result = await run_in_threadpool(
        writes.submit_q_function,
        engine,
        name,
        body,
        media,
        weight,
        label,
        limits,
        idempotency_key,
        ledger_filters.tags_from_terms(tag),
    )
    return written(result)


@router.post(
    "/trajectories",
    status_code=201,
    response_model=ContributionOut,
    responses=errors(404, 409, 413, 415, 422),
    dependencies=[JSON_ONLY],
    openapi_extra=_body_doc(TrajectoriesIn, npz=False),
)
async def submit_trajectories(
    name: DomainName,
    body: WriteBodyDep,
    engine: EngineDep,
    limits: LimitsDep,
    idempotency_key: IdempotencyKeyDep,
    _: WriterDep,
) -> Response:
    result = await run_in_threadpool(writes.submit_trajectories, engine, name, body, limits, idempotency_key)
    return written(result)


@router.get("/contributions", response_model=ContributionList, responses=errors(404))
async def list_contributions(
    name: DomainName,
    engine: EngineDep,
    _: ReaderDep,
    after: Annotated[
        int | None, Query(ge=0, le=MAX_ID, description="Only contributions with a larger id.")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    tag: Annotated[
        list[str], Query(description="Only contributions tagged `key:value`; repeat to require several.")
    ] = [],  # noqa: B006
) -> Response:
    wanted = [ledger_filters.parse_term(term) for term in tag[: ledger_filters.MAX_FILTER_TERMS + 1]]
    if len(wanted) > ledger_filters.MAX_FILTER_TERMS:
        raise InvalidInput(
            f"at most {ledger_filters.MAX_FILTER_TERMS} tag filters", details={"got": len(tag)}
        )
    page = await run_in_threadpool(contributions.list_page, engine, name, after, limit, wanted)
    return json_response(contribution_list(page))


@router.delete("/contributions/{contribution_id}", response_model=ContributionOut, responses=errors(404, 409))
async def retract_contribution(
    name: DomainName,
    contribution_id: Annotated[int, Path(ge=0, le=MAX_ID)],
    engine: EngineDep,
    idempotency_key: IdempotencyKeyDep,
    _: WriterDep,
) -> Response:
    result = await run_in_threadpool(writes.retract, engine, name, contribution_id, idempotency_key)
    return written(result, status_code=200)
