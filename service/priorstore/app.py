"""The application factory: the engine lives on app.state, nothing heavy happens at import."""

import gc
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi_offline import FastAPIOffline
from sqlalchemy.exc import InterfaceError, OperationalError, SQLAlchemyError
from starlette.exceptions import HTTPException as StarletteHTTPException

from . import metrics
from .api import (
    contribution_routes,
    docs_assets,
    domain_routes,
    feature_routes,
    freed_memory,
    health_routes,
    info_routes,
    key_routes,
    prior_read_routes,
    prior_routes,
    transfer_routes,
    ui_forward,
    ui_routes,
    write_process,
)
from .api.answers import json_bytes
from .api.key_cache import KeyCache
from .api.limits import RequestLimits
from .api.observe import RequestObserver, configure_access_log, log_as_text
from .api.schemas import PriorQueryIn, QFunctionIn, TrajectoriesIn
from .errors import PriorStoreError
from .ops.export_format import ExportDocument
from .reads import inline_reads
from .reads.hot_tables import HotTables
from .reads.read_lane import ReadLane
from .reads.snapshot_cache import SnapshotCache
from .settings import Limits, Settings
from .store.db import make_engine
from .store.migrate import head_revision, upgrade_to_head
from .store.replicas import ReadEngines, replica_engine

#: FastAPI's 400 for a JSON body it cannot decode.
UNDECODED_BODY = "There was an error parsing the body"
HTTP_ERROR_TYPES = {
    400: "bad_request",
    404: "not_found",
    405: "method_not_allowed",
    408: "request_timeout",
    413: "payload_too_large",
}


def _error(status: int, error_type: str, message: str, details: Any = None) -> Response:
    body = {"error": {"type": error_type, "message": message, "details": details}}
    return Response(json_bytes(body), status_code=status, media_type="application/json")


def _install_error_handlers(app: FastAPI) -> None:
    """Every error, ours or the framework's, leaves in the one shape of docs/design.md ("Errors")."""

    @app.exception_handler(PriorStoreError)
    async def _store_error(_: Request, exc: PriorStoreError) -> Response:
        response = Response(
            json_bytes(exc.to_body()), status_code=exc.status_code, media_type="application/json"
        )
        if exc.status_code == 503:  # unavailable for a moment: say when to come back
            response.headers["Retry-After"] = "1"
        return response

    @app.exception_handler(RequestValidationError)
    async def _validation_error(_: Request, exc: RequestValidationError) -> Response:
        details = [
            {"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
            for e in exc.errors()
        ]
        if details and all(d["loc"][:1] == ["body"] for d in details):  # as `parse_json` says it
            for detail in details:
                detail["loc"] = detail["loc"][1:]
            return _error(422, "invalid_input", "the request body does not match the schema", details)
        return _error(422, "invalid_input", "the request does not match the schema", details)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_: Request, exc: StarletteHTTPException) -> Response:
        if exc.detail == UNDECODED_BODY:  # a JSON body that is not UTF-8: a body that does not hold
            return _error(422, "invalid_input", "the request body is not JSON (it must be UTF-8)")
        error_type = HTTP_ERROR_TYPES.get(exc.status_code, "http_error")
        response = _error(exc.status_code, error_type, str(exc.detail), getattr(exc, "details", None))
        response.headers.update(exc.headers or {})  # e.g. the Allow header of a 405
        return response

    @app.exception_handler(SQLAlchemyError)
    async def _database_error(_: Request, exc: SQLAlchemyError) -> Response:
        metrics.DATABASE_ERRORS.inc()
        if isinstance(exc, OperationalError | InterfaceError):  # unreachable, not a bad request
            response = _error(503, "unavailable", "the database is unavailable; retry later")
            response.headers["Retry-After"] = "1"
            return response
        return _error(500, "internal_error", "the database failed; the request changed nothing")

    @app.exception_handler(Exception)
    async def _unexpected(_: Request, exc: Exception) -> Response:
        response = _error(500, "internal_error", "the server failed; the request changed nothing")
        # uvicorn closes the connection after an unhandled error: say so, so that a client
        # on keep-alive opens a new one rather than sending its next request into a reset.
        response.headers["Connection"] = "close"
        return response


def _openapi_with_raw_bodies(app: FastAPI) -> dict[str, Any]:
    """Routes that read raw bodies (JSON or npz) reference these schemas by name."""
    if app.openapi_schema is None:
        # The hot GET reads are plain Starlette routes: their description is `described`'s.
        routes = [*prior_read_routes.described.routes, *app.routes]
        schema = get_openapi(title=app.title, version=app.version, routes=routes)
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        for model in (QFunctionIn, TrajectoriesIn, PriorQueryIn, ExportDocument):
            model_schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
            components.update(model_schema.pop("$defs", {}))
            components[model.__name__] = model_schema
        _document_long_urls(schema)
        app.openapi_schema = schema
    return app.openapi_schema


def _document_long_urls(schema: dict[str, Any]) -> None:
    """Every operation can answer 414: the limits refuse an over-long URL before any route."""
    too_long = {
        "description": "The URL is longer than MAX_URL_BYTES.",
        "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorOut"}}},
    }
    for operations in schema["paths"].values():
        for operation in operations.values():
            operation.setdefault("responses", {}).setdefault("414", too_long)


def _freeze_start_up() -> None:
    """What the first start-up in a process made lives as long as the process: the collector's
    full passes skip it (one over ~145,000 objects cost a 10,000-key query 96-183 ms). Once a
    process: a test process starts hundreds of apps, and a collection at each start doubled
    their time."""
    if gc.get_freeze_count() == 0:
        gc.collect()
        gc.freeze()


def create_app(
    settings: Settings | None = None,
    *,
    migrate: bool = True,
    write_process_too: bool = True,
    owns_write_process: bool = False,
) -> FastAPI:
    """Build an app for one database; `migrate` brings its schema to head at start-up, and
    `write_process_too` starts the process big writes are done in (`api.write_process`).

    `owns_write_process` (a server process's one app) stops that process when the app ends,
    so a server that then ends by its signal leaves none of it behind; the apps of a test
    process, hundreds, share one."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if migrate:
            upgrade_to_head(settings.database_url)
        app.state.engine = make_engine(settings.database_url, settings.sqlite_busy_timeout_ms)
        app.state.schema_head = head_revision(settings.database_url)
        key_engine = make_engine(settings.database_url, settings.sqlite_busy_timeout_ms, pool_size=1)
        app.state.key_cache = KeyCache(key_engine, settings.auth_cache_seconds)
        app.state.snapshot_cache = SnapshotCache(settings.snapshot_cache_bytes)
        app.state.hot_tables = HotTables(settings.hot_table_bytes)
        app.state.read_lane = ReadLane(settings.history_reads, settings.history_reads_per_domain)
        replicas = [replica_engine(url) for url in settings.read_database_urls()]
        app.state.read_engines = ReadEngines(app.state.engine, replicas, settings.replica_down_seconds)
        freed_memory.keep()  # a big body reuses the last one's memory (no page faults on the loop)
        if write_process_too:
            write_process.start()  # its imports take a second or two: not on the first big write
        _freeze_start_up()
        try:
            yield
        finally:
            app.state.hot_tables.close()  # a load in flight ends before its engine goes
            inline_reads.release(app.state.engine)
            app.state.read_engines.dispose()
            app.state.engine.dispose()
            app.state.key_cache.close()
            if settings.ui_socket is not None:
                await ui_forward.close(app)
            if owns_write_process:
                await run_in_threadpool(write_process.stop)

    # Swagger UI and ReDoc from assets in an installed package, so /docs works offline.
    app = FastAPIOffline(
        title="action-priors store",
        version="1",
        description="Dirichlet action priors per observation, shared by many learners.",
        lifespan=lifespan,
        # The service has its own metrics and logs; FastAPI's OpenTelemetry hooks cost ~5%.
        telemetry={"tracing": False, "metrics": False, "logs": False, "operation_spans": False},
        swagger_ui_parameters={"validatorUrl": None},  # no badge fetched from validator.swagger.io
    )
    app.state.settings = settings
    app.state.limits = Limits.of(settings)
    _install_error_handlers(app)
    app.add_middleware(prior_read_routes.HotReads)  # innermost: after the limits, before FastAPI's layers
    app.add_middleware(RequestLimits, settings=settings)
    if settings.access_log:  # outermost, so it logs the limits' refusals too
        logger, text = configure_access_log(settings), log_as_text(settings)
        app.add_middleware(RequestObserver, logger=logger, quiet_successes=text)
    # The hottest routes first: a request is matched against the routes in this order.
    app.router.routes[:0] = prior_read_routes.ROUTES
    app.router.routes.insert(len(prior_read_routes.ROUTES), docs_assets.redoc_bundle_route())
    for module in (
        prior_routes,
        contribution_routes,
        domain_routes,
        feature_routes,
        transfer_routes,
        key_routes,
        info_routes,
        health_routes,
    ):
        app.include_router(module.router)
    if settings.ui_socket is not None:  # the read-only dashboard at /ui, outside the API's description
        ui_forward.mount(app, settings.ui_socket)
    else:
        ui_routes.mount(app)
    app.openapi = lambda: _openapi_with_raw_bodies(app)  # type: ignore[method-assign]
    return app


def create_served_app() -> FastAPI:
    """The factory `priorstore serve` hands to uvicorn: settings from the environment, and
    the schema already migrated once by the parent process (so workers never race on it)."""
    return create_app(Settings(), migrate=False, owns_write_process=True)


def create_dashboard_app() -> FastAPI:
    """The factory of the dashboard's own process (`ops.dashboard_process`): only its pages
    are asked for, so it starts no write process; it loads every domain unless told not to."""
    settings = Settings(ui_socket=None)
    if settings.ui_preload is None:
        settings = settings.model_copy(update={"ui_preload": True})
    return create_app(settings, migrate=False, write_process_too=False)
