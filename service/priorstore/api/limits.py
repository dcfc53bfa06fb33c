"""Refuse before reading: one ASGI layer in front of every route checks what a request costs.

FastAPI reads and parses a body before it resolves any dependency, so a check in a route or a
dependency comes after the cost. This layer answers from the request line and headers alone:
an over-long URL (414), oversized headers (431), a missing or unknown API key (401), then a
declared `Content-Length` past the body limit (413). A body sent without a length is counted
as it streams and cut off at the limit, and a client that stops sending mid-body, or trickles
it in for longer than `body_total_timeout_seconds` in all, gets 408.
Roles and domain scopes stay with the routes' dependencies: they need the route's path.
"""

import asyncio
import hmac
import time
from typing import Any

from sqlalchemy.exc import InterfaceError, OperationalError
from starlette.exceptions import HTTPException
from starlette.requests import Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .. import metrics
from ..errors import PayloadTooLarge, PriorStoreError, ServiceUnavailable
from ..settings import Settings
from .answers import json_bytes
from .auth import authenticate_async

PROTECTED_PREFIX = "/v1/"  # health and the API docs answer without a key
METRICS_PATH = "/metrics"  # every domain's name and version: a key, or the metrics token


class BodyRefused(HTTPException):
    """Raised from `receive` mid-body; FastAPI re-raises HTTPExceptions from the body read."""

    def __init__(self, status_code: int, message: str, details: Any = None) -> None:
        # The rest of the body is never read: the connection cannot carry another request.
        super().__init__(status_code, message, headers={"Connection": "close"})
        self.details = details


class UriTooLong(PriorStoreError):
    status_code = 414
    error_type = "uri_too_long"


class HeadersTooLarge(PriorStoreError):
    status_code = 431
    error_type = "headers_too_large"


async def _send_error(send: Send, error: PriorStoreError) -> None:
    body = json_bytes(error.to_body())
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if error.status_code in (401, 413, 414, 431):
        headers.append((b"connection", b"close"))  # the unread body must not be taken as a request
    if error.status_code == 503:
        headers.append((b"retry-after", b"1"))
    await send({"type": "http.response.start", "status": error.status_code, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class RequestLimits:
    """The cheap checks, in the order of what they cost the server to skip."""

    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app = app
        self.settings = settings

    def _too_large(self) -> PayloadTooLarge:
        limit = self.settings.max_body_bytes
        return PayloadTooLarge(f"the body is larger than {limit} bytes", details={"max_body_bytes": limit})

    async def _refusal(self, scope: Scope) -> PriorStoreError | None:
        settings = self.settings
        url_bytes = len(scope.get("raw_path") or scope["path"].encode()) + len(scope.get("query_string", b""))
        if url_bytes > settings.max_url_bytes:
            return UriTooLong(
                f"the URL is longer than {settings.max_url_bytes} bytes",
                details={"max_url_bytes": settings.max_url_bytes},
            )
        headers = scope["headers"]
        if sum(len(name) + len(value) for name, value in headers) > settings.max_header_bytes:
            return HeadersTooLarge(
                f"the headers are larger than {settings.max_header_bytes} bytes",
                details={"max_header_bytes": settings.max_header_bytes},
            )
        path = scope["path"]
        if path == METRICS_PATH and self._metrics_token_sent(headers):
            scope.setdefault("state", {})["metrics_token"] = True
        elif path.startswith(PROTECTED_PREFIX) or path == METRICS_PATH:
            try:
                scope.setdefault("state", {})["api_key"] = await authenticate_async(Request(scope))
            except PriorStoreError as exc:
                return exc
            except (OperationalError, InterfaceError):  # the key look-up could not reach the database
                metrics.DATABASE_ERRORS.inc()
                return ServiceUnavailable("the database is unavailable; retry later")
        for name, value in headers:
            if name == b"content-length" and value.isdigit() and int(value) > settings.max_body_bytes:
                return self._too_large()
        return None

    def _metrics_token_sent(self, headers: list[tuple[bytes, bytes]]) -> bool:
        """Whether the request carries `Authorization: Bearer <METRICS_TOKEN>` (a scraper's)."""
        token = self.settings.metrics_token
        if not token:
            return False
        expected = f"Bearer {token}".encode()
        return any(
            name == b"authorization" and hmac.compare_digest(value, expected) for name, value in headers
        )

    def _counted(self, receive: Receive) -> Receive:
        limit, timeout = self.settings.max_body_bytes, self.settings.body_read_timeout_seconds
        total = self.settings.body_total_timeout_seconds
        received = 0
        complete = False
        deadline: float | None = None

        async def counted_receive() -> Message:
            nonlocal received, complete, deadline
            if complete:  # after the body: a disconnect may take as long as it takes
                return await receive()
            now = time.monotonic()
            deadline = now + total if deadline is None else deadline
            # Which bound this wait ends at: the event loop may wake a timer a moment early,
            # so the clock after a time-out cannot say whether the total bound was reached.
            until_total = deadline - now <= timeout
            wait = min(timeout, deadline - now)
            try:
                if wait <= 0:
                    raise TimeoutError
                message = await asyncio.wait_for(receive(), wait)
            except TimeoutError:
                if until_total:
                    raise BodyRefused(
                        408,
                        f"the body did not arrive within {total:g} s",
                        {"body_total_timeout_seconds": total},
                    ) from None
                raise BodyRefused(408, f"no part of the body arrived for {timeout} s") from None
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                complete = not message.get("more_body", False)
                if received > limit:
                    too_large = self._too_large()
                    raise BodyRefused(413, too_large.message, too_large.details)
            return message

        return counted_receive

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        refusal = await self._refusal(scope)
        if refusal is not None:
            await _send_error(send, refusal)
            return
        await self.app(scope, self._counted(receive), send)
