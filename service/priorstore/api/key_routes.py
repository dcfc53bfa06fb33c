"""Key management over HTTP, for admins whose key is not limited to one domain."""

from dataclasses import asdict

from fastapi import APIRouter, Request, Response
from starlette.concurrency import run_in_threadpool

from ..store import api_keys
from .auth import AdminDep, require_unscoped
from .deps import EngineDep, IdempotencyKeyDep
from .media import JSON_ONLY
from .responses import errors, json_response
from .schemas import KeyCreated, KeyIn, KeyList, KeyOut

router = APIRouter(prefix="/v1/keys", tags=["keys"])


@router.post(
    "",
    status_code=201,
    response_model=KeyCreated,
    responses=errors(400, 401, 403, 413, 415, 422),
    dependencies=[JSON_ONLY],
)
async def create_key(
    request: Request, body: KeyIn, engine: EngineDep, key: AdminDep, idempotency_key: IdempotencyKeyDep
) -> Response:
    """A retry with the same Idempotency-Key revokes the key its first attempt made and
    answers with a new one (the first secret cannot be shown again). The first key turns
    auth on for the very next request."""
    require_unscoped(key)
    secret, info = await run_in_threadpool(
        api_keys.create, engine, body.role, body.domain, body.label, idempotency_key
    )
    request.app.state.key_cache.forget()
    return json_response(KeyCreated(key=secret, **asdict(info)), status_code=201)


@router.get("", response_model=KeyList, responses=errors(401, 403))
async def list_keys(engine: EngineDep, key: AdminDep) -> Response:
    require_unscoped(key)
    found = await run_in_threadpool(api_keys.list_all, engine)
    return json_response(KeyList(keys=[KeyOut(**asdict(info)) for info in found]))


@router.delete("/{prefix}", response_model=KeyOut, responses=errors(401, 403, 404))
async def revoke_key(request: Request, prefix: str, engine: EngineDep, key: AdminDep) -> Response:
    require_unscoped(key)
    revoked = await run_in_threadpool(api_keys.revoke, engine, prefix)
    request.app.state.key_cache.forget()  # the revoked key stops working with this answer
    return json_response(KeyOut(**asdict(revoked)))
