"""A lean HTTP/1.1 keep-alive connection for load models that share the cores with the server.

It sends the SDK's own `Call`s (method, path, params, body, headers) as raw bytes over one
asyncio stream, and reads back the status, the headers and the body's length; the body itself
is read and dropped. One learner holds one connection, as a learner process
holds one `httpx.Client`.
"""

from __future__ import annotations

import asyncio
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlencode, urlsplit

from actionpriors.client.transport import Call

_CONTENT_LENGTH = re.compile(rb"(?im)^content-length: *(\d+)\r$")
_HEADER = re.compile(rb"(?m)^([^:\r\n]+): *([^\r\n]*)\r$")


@dataclass(frozen=True)
class Answer:
    status: int
    headers: Mapping[str, str]  # lower-case names
    body_bytes: int  # read and dropped


class LeanConnection:
    """One keep-alive connection; `send` is not reentrant (one request in flight, as HTTP/1.1)."""

    def __init__(self, base_url: str) -> None:
        parts = urlsplit(base_url)
        self.host, self.port = parts.hostname or "127.0.0.1", parts.port or 80
        self.netloc = parts.netloc
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None

    async def open(self) -> None:
        self._reader, self._writer = await asyncio.open_connection(self.host, self.port)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
        self._reader = self._writer = None

    def request_bytes(self, call: Call[Any], extra: Mapping[str, str] | None = None) -> bytes:
        query = urlencode({k: v for k, v in (call.params or {}).items() if v not in (None, [])}, doseq=True)
        target = call.path + (f"?{query}" if query else "")
        headers = {"Host": self.netloc, "Accept": "application/json", **call.headers, **(extra or {})}
        if call.content is not None:
            headers["Content-Length"] = str(len(call.content))
        head = "".join(f"{k}: {v}\r\n" for k, v in headers.items())
        return f"{call.method} {target} HTTP/1.1\r\n{head}\r\n".encode() + (call.content or b"")

    async def send(self, call: Call[Any], extra: Mapping[str, str] | None = None) -> Answer:
        """One request and its answer; a connection the server closed is opened again first."""
        if self._reader is None or self._writer is None:
            await self.open()
        assert self._reader is not None and self._writer is not None
        self._writer.write(self.request_bytes(call, extra))
        head = await self._reader.readuntil(b"\r\n\r\n")
        status = int(head[9:12])
        headers = {k.decode().lower(): v.decode() for k, v in _HEADER.findall(head)}
        length = _CONTENT_LENGTH.search(head)
        if length is None and status not in (204, 304):
            raise RuntimeError(f"an answer without Content-Length (status {status}): {head[:200]!r}")
        size = int(length.group(1)) if length else 0
        await self._drop(size)
        if headers.get("connection", "").lower() == "close":
            self.close()
        return Answer(status, headers, size)

    async def _drop(self, size: int) -> None:
        assert self._reader is not None
        left = size
        while left:  # a snapshot is dropped as it arrives: 1,000 learners must not hold 1,000 copies
            chunk = await self._reader.read(min(left, 1 << 16))
            if not chunk:
                raise asyncio.IncompleteReadError(b"", left)
            left -= len(chunk)
