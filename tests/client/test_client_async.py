"""AsyncPriorClient against the real app through httpx's ASGI transport, on both databases."""

from collections.abc import AsyncIterator

import httpx
import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from actionpriors.client import AsyncPriorClient
from actionpriors.errors import ConflictError, NotFoundError, PermissionDeniedError
from priorstore.app import create_app
from priorstore.settings import Settings

ACTIONS = ["N", "S", "E", "W"]


@pytest.fixture
async def app(settings: Settings) -> AsyncIterator[FastAPI]:
    """The app with its lifespan run: ASGITransport alone does not start it."""
    app = create_app(settings)
    async with app.router.lifespan_context(app):
        yield app


class DropFirstSubmission(httpx.AsyncBaseTransport):
    """Applies the first Q-function submission on the real app, then loses its answer."""

    def __init__(self, app: FastAPI) -> None:
        self.inner = httpx.ASGITransport(app=app)
        self.dropped = False
        self.writes: list[str] = []

    async def handle_async_request(self, request: httpx.Request) -> httpx.Response:
        response = await self.inner.handle_async_request(request)
        if request.url.path.endswith("/q-functions"):
            self.writes.append(request.headers["Idempotency-Key"])
            if not self.dropped:
                self.dropped = True
                await response.aread()
                raise httpx.ReadTimeout("answer lost", request=request)
        return response


async def test_every_method(app: FastAPI) -> None:
    http = httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://store")
    async with http, AsyncPriorClient(http_client=http) as client:
        assert await client.health() == {"status": "ok"}
        assert (await client.ready())["status"] == "ready"
        assert (await client.create_domain("maze", ACTIONS, pseudocount=1.0)).version == 0
        assert [d.name for d in await client.list_domains()] == ["maze"]
        q = np.array([[1, 2, 3, 3], [0, 0, 0, 1], [5, 0, 0, 0]], dtype=float)
        [first] = await client.submit_q_function("maze", q, ["a", "a", "b"])
        [json_q] = await client.submit_q_function("maze", q[:1], ["c"], format="json")
        [walk] = await client.submit_trajectories("maze", [[("a", 0), ("d", None)]])
        assert (walk.kind, walk.version) == ("trajectories", 3)

        priors = await client.priors("maze", ["a", "b", "c", "new"], mode="alpha")
        assert priors.priors.tolist() == [[2, 1, 1.5, 2.5], [2, 1, 1, 1], [1, 1, 1.5, 1.5], [1, 1, 1, 1]]
        assert priors.known.tolist() == [True, True, True, False]
        snapshot = await client.snapshot("maze")
        assert snapshot is not None and snapshot["observations"] == ["a", "b", "c"]
        assert await client.snapshot("maze", etag=snapshot["etag"]) is None

        page = await client.list_contributions("maze", limit=2)
        assert [c.id for c in page.contributions] == [first.id, json_q.id]
        assert [c.id async for c in client.iter_contributions("maze", page_size=1)] == [
            first.id,
            json_q.id,
            walk.id,
        ]
        assert (await client.retract("maze", first.id)).retracted_version == 4
        with pytest.raises(ConflictError):
            await client.retract("maze", first.id)
        assert (await client.get_domain("maze")).n_contributions == 2
        await client.delete_domain("maze")
        with pytest.raises(NotFoundError):
            await client.get_domain("maze")


async def test_a_retried_write_counts_once(app: FastAPI) -> None:
    transport = DropFirstSubmission(app)
    sleeps: list[float] = []

    async def sleep(seconds: float) -> None:
        sleeps.append(seconds)

    async with httpx.AsyncClient(transport=transport) as http:
        client = AsyncPriorClient(http_client=http, sleep=sleep)
        await client.create_domain("maze", ACTIONS, pseudocount=1.0)
        [again] = await client.submit_q_function("maze", np.array([[0, 1.0, 0, 0]]), ["a"])
        assert transport.writes[0] == transport.writes[1] and len(sleeps) == 1
        assert again.replayed
        domain = await client.get_domain("maze")
        assert (domain.version, domain.n_contributions) == (1, 1)
        assert (await client.priors("maze", ["a"], mode="alpha")).priors.tolist() == [[1, 2, 1, 1]]


async def test_the_async_ensure_domain_reuses_the_domain_for_a_writer(
    secured: tuple[TestClient, dict[str, str]],
) -> None:
    http, made = secured
    transport = httpx.ASGITransport(app=http.app)
    async with httpx.AsyncClient(transport=transport, base_url="http://store") as inner:
        client = AsyncPriorClient(http_client=inner, api_key=made["writer"])
        assert (await client.ensure_domain("maze", ACTIONS)).name == "maze"
        with pytest.raises(PermissionDeniedError):
            await client.ensure_domain("other", ACTIONS)
