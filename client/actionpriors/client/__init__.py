"""HTTP clients of the prior store: `PriorClient` and its `AsyncPriorClient` twin.

Each is composed of one class per resource (`domains`, `contributions`, `priors`, `keys`,
`transfer`, and the store's `status`), which hold their request builders and their sync and
async twins side by side; `transport` is what they share (configuration, retries, sending).
The public types they return live in `actionpriors.client.types`.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from functools import partial
from types import TracebackType

import httpx

from actionpriors.client.contributions import AsyncContributions, Contributions
from actionpriors.client.domains import AsyncDomains, Domains
from actionpriors.client.keys import AsyncKeys, Keys
from actionpriors.client.priors import AsyncPriorReads, PriorReads
from actionpriors.client.status import AsyncStatus, Status
from actionpriors.client.transfer import AsyncTransfer, Transfer
from actionpriors.client.transport import DEFAULT_CHUNK_ROWS


class PriorClient(Domains, Contributions, PriorReads, Keys, Transfer, Status):
    """A blocking client; reuse one per process (it pools connections).

    `base_url` and `api_key` default to PRIORSTORE_URL and PRIORSTORE_API_KEY (then to an
    injected client's base URL, then http://127.0.0.1:8000); `api_key=""` sends no key.

    `http_client` may be any `httpx.Client`, a FastAPI `TestClient` included; an injected
    client keeps its own timeout and is the caller's to close. `sleep` is how the client
    waits between retries.
    """

    def __init__(
        self,
        *,
        base_url: str | None = None,
        api_key: str | None = None,
        timeout: float = 30.0,
        max_retries: int = 3,
        http_client: httpx.Client | None = None,
        chunk_rows: int = DEFAULT_CHUNK_ROWS,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        new_http = partial(httpx.Client, timeout=timeout)
        super().__init__(base_url, api_key, max_retries, chunk_rows, http_client, new_http)
        self._sleep = sleep

    def close(self) -> None:
        """Close the connection pool, unless the HTTP client was injected (the caller's)."""
        if self._owns_http:
            self._http.close()

    def __enter__(self) -> PriorClient:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class AsyncPriorClient(
    AsyncDomains, AsyncContributions, AsyncPriorReads, AsyncKeys, AsyncTransfer, AsyncStatus
):
    """The asyncio twin of `PriorClient`, with the same methods awaited."""

    def __init__(
        self,
        *,
        base_url: str | None = None,
        api_key: str | None = None,
        timeout: float = 30.0,
        max_retries: int = 3,
        http_client: httpx.AsyncClient | None = None,
        chunk_rows: int = DEFAULT_CHUNK_ROWS,
        sleep: Callable[[float], Awaitable[None]] = asyncio.sleep,
    ) -> None:
        new_http = partial(httpx.AsyncClient, timeout=timeout)
        super().__init__(base_url, api_key, max_retries, chunk_rows, http_client, new_http)
        self._sleep = sleep

    async def close(self) -> None:
        """Close the connection pool, unless the HTTP client was injected (the caller's)."""
        if self._owns_http:
            await self._http.aclose()

    async def __aenter__(self) -> AsyncPriorClient:
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()
