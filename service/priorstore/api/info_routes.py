"""What this store is: its database, schema revision, auth state and workers."""

from dataclasses import asdict, replace

from fastapi import APIRouter, Request, Response
from starlette.concurrency import run_in_threadpool

from ..ops import about
from .auth import ReaderDep
from .responses import errors, json_response
from .schemas import InfoOut

router = APIRouter(tags=["health"])


@router.get("/v1/info", response_model=InfoOut, responses=errors(401, 403))
async def info(request: Request, key: ReaderDep) -> Response:
    """A key limited to one domain is not told where the database lives (its path or host)."""
    state = request.app.state
    facts = await run_in_threadpool(about.describe, state.engine, state.settings, state.schema_head)
    if key is not None and key.domain is not None:
        facts = replace(facts, database=None, read_replicas=())
    url = str(request.base_url).rstrip("/")
    return json_response(InfoOut(url=url, docs=f"{url}/docs", **asdict(facts)))
