"""Domain routes: create, list, read, delete."""

from typing import Annotated

from fastapi import APIRouter, Query, Response
from starlette.concurrency import run_in_threadpool

from ..ops.export_format import DomainIn, DomainName
from ..store import domains
from . import writes
from .auth import AdminDep, ReaderDep, require_domain_scope
from .deps import EngineDep, IdempotencyKeyDep, LimitsDep
from .media import JSON_ONLY
from .responses import domain_list, domain_out, errors, json_response, written
from .schemas import DomainList, DomainOut

router = APIRouter(prefix="/v1/domains", tags=["domains"], responses=errors(401, 403))


@router.post(
    "",
    status_code=201,
    response_model=DomainOut,
    responses=errors(400, 409, 413, 415, 422),
    dependencies=[JSON_ONLY],
)
async def create_domain(
    body: DomainIn,
    engine: EngineDep,
    limits: LimitsDep,
    idempotency_key: IdempotencyKeyDep,
    key: AdminDep,
) -> Response:
    require_domain_scope(key, body.name)
    return written(
        await run_in_threadpool(writes.create_domain, engine, body, limits.max_actions, idempotency_key)
    )


@router.get("", response_model=DomainList, responses=errors(422))
async def list_domains(
    engine: EngineDep,
    key: ReaderDep,
    after: Annotated[
        DomainName | None, Query(description="Only domains whose name sorts after this.")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> Response:
    only = key.domain if key is not None else None
    return json_response(domain_list(await run_in_threadpool(domains.list_page, engine, after, limit, only)))


@router.get("/{name}", response_model=DomainOut, responses=errors(404))
async def get_domain(name: DomainName, engine: EngineDep, _: ReaderDep) -> Response:
    return json_response(domain_out(await run_in_threadpool(domains.get, engine, name)))


@router.delete("/{name}", status_code=204, responses=errors(404))
async def delete_domain(name: DomainName, engine: EngineDep, _: AdminDep) -> Response:
    await run_in_threadpool(domains.remove, engine, name)
    return Response(status_code=204)
