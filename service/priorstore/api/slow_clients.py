"""uvicorn's httptools protocol with bounds on the request head, which an ASGI app never sees.

The app is called only once a request's head is complete, so a client that sends its
headers a byte a minute, or headers without end, holds a connection and memory before any
check of ours can run. This protocol gives each head `HEADER_READ_TIMEOUT_SECONDS` to arrive
(408) and caps its bytes (431), answering in the one error shape. Keep-alive idling between
requests stays uvicorn's `timeout_keep_alive`; the body's pace is bounded by `api.limits`.
"""

import asyncio
import functools
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from ..settings import Settings
from .answers import json_bytes

REASONS = {408: b"Request Timeout", 431: b"Request Header Fields Too Large"}
LINGER_SECONDS = 1.0  # after a refusal, unread bytes are drained this long before closing


@functools.cache
def _settings() -> Settings:
    return Settings()  # the served process's environment, read once


def _raw_error(status: int, error_type: str, message: str, details: Any) -> bytes:
    body = json_bytes({"error": {"type": error_type, "message": message, "details": details}})
    head = (
        f"HTTP/1.1 {status} ".encode()
        + REASONS[status]
        + b"\r\ncontent-type: application/json\r\nconnection: close\r\n"
        + f"content-length: {len(body)}\r\n\r\n".encode()
    )
    return head + body


class BoundedHttpToolsProtocol(HttpToolsProtocol):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        settings = _settings()
        self._head_timeout = settings.header_read_timeout_seconds
        self._head_limit = 2 * (settings.max_url_bytes + settings.max_header_bytes)  # the app checks each
        self._in_head = True
        self._head_bytes = 0
        self._head_timer: asyncio.TimerHandle | None = None
        self._refused = False

    def _await_head(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
        self._head_timer = self.loop.call_later(self._head_timeout, self._head_too_slow)

    def _refuse(self, status: int, error_type: str, message: str, details: Any) -> None:
        """Answer, then drain what the client still sends for a moment before closing: a
        close with unread bytes is a reset, which can destroy the answer in flight."""
        if self.transport.is_closing() or self._refused:
            return
        self._refused = True
        self.transport.write(_raw_error(status, error_type, message, details))
        if self.transport.can_write_eof():
            self.transport.write_eof()
        self.loop.call_later(LINGER_SECONDS, self.transport.close)

    def _head_too_slow(self) -> None:
        if self._in_head:
            seconds = self._head_timeout
            self._refuse(
                408,
                "request_timeout",
                f"the request head did not arrive within {seconds:g} s",
                {"header_read_timeout_seconds": seconds},
            )

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._await_head()

    def connection_lost(self, exc: Exception | None) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self._refused:
            return  # drained, never parsed
        if self._in_head:
            self._head_bytes += len(data)
        super().data_received(data)
        if self._in_head and self._head_bytes > self._head_limit:
            limit = self._head_limit
            self._refuse(
                431, "headers_too_large", f"the request head is larger than {limit} bytes", {"limit": limit}
            )

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._await_head()

    def on_headers_complete(self) -> None:
        self._in_head = False
        if self._head_timer is not None:
            self._head_timer.cancel()
        super().on_headers_complete()

    def on_message_complete(self) -> None:
        super().on_message_complete()
        self._in_head, self._head_bytes = True, 0  # the next bytes start the next head
