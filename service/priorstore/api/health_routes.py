"""Liveness and readiness: alive means the process answers; ready means the database does too."""

from fastapi import APIRouter, Request, Response
from sqlalchemy import text
from starlette.concurrency import run_in_threadpool

from .. import metrics
from ..errors import Forbidden, ServiceUnavailable
from ..store.migrate import current_revision
from .responses import errors, json_response
from .schemas import Health

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
async def healthz() -> Response:
    return json_response(Health(status="ok"))


def _check_ready(request: Request) -> None:
    engine = request.app.state.engine
    try:
        with engine.connect() as conn:
            conn.execute(text("SELECT 1"))
        revision = current_revision(engine)
    except Exception as exc:  # any failure to reach the database means not ready
        raise ServiceUnavailable("the database is unreachable", details=type(exc).__name__) from None
    head = request.app.state.schema_head
    if revision != head:
        raise ServiceUnavailable(
            "the database schema is not at the migrations' head",
            details={"current": revision, "head": head},
        )


@router.get("/readyz", response_model=Health, responses=errors(503))
async def readyz(request: Request) -> Response:
    await run_in_threadpool(_check_ready, request)
    return json_response(Health(status="ready"))


@router.get(
    "/metrics",
    response_class=Response,
    responses={200: {"content": {"text/plain": {}}}, **errors(401, 403)},
)
async def metrics_page(request: Request) -> Response:
    """Prometheus text format. It names every domain, so with auth on it takes a key for
    every domain (any role) or the metrics token (`METRICS_TOKEN`), checked by the limits layer."""
    state = request.scope.get("state", {})
    key = state.get("api_key")
    if not state.get("metrics_token") and key is not None and key.domain is not None:
        raise Forbidden(
            "/metrics names every domain: it takes a key for every domain or the metrics token",
            details={"domain": key.domain},
        )
    body = await run_in_threadpool(metrics.exposition, request.app.state.engine)
    return Response(body, media_type="text/plain; version=0.0.4; charset=utf-8")
