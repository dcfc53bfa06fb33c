"""Export a domain's ledger; import one into this store (merging by adding counts)."""

from fastapi import APIRouter, Response
from starlette.concurrency import run_in_threadpool

from ..ops import transfer
from ..ops.export_format import DomainName, ExportDocument
from .auth import AdminDep, ReaderDep, require_domain_scope
from .deps import BodyDep, EngineDep, LimitsDep
from .media import JSON_ONLY
from .responses import errors, import_result, json_response
from .schemas import ImportResult

router = APIRouter(prefix="/v1", tags=["transfer"])


@router.get("/domains/{name}/export", response_model=ExportDocument, responses=errors(401, 403, 404))
async def export_domain(name: DomainName, engine: EngineDep, _: ReaderDep) -> Response:
    return json_response(await run_in_threadpool(transfer.export_domain, engine, name))


@router.post(
    "/import",
    response_model=ImportResult,
    responses=errors(401, 403, 409, 413, 415, 422),
    dependencies=[JSON_ONLY],
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ExportDocument"}}},
        }
    },
)
async def import_domain(body: BodyDep, engine: EngineDep, limits: LimitsDep, key: AdminDep) -> Response:
    document = await run_in_threadpool(transfer.parse_document, body)  # big bodies: off the event loop
    require_domain_scope(key, document.domain.name)
    result = await run_in_threadpool(transfer.import_document, engine, document, limits)
    return json_response(import_result(result))
