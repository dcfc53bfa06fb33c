"""The store's own state: liveness, readiness, its facts (GET /v1/info) and its metrics."""

from __future__ import annotations

from typing import Any

from actionpriors.client import wire
from actionpriors.client.transport import AsyncAPI, Call, SyncAPI
from actionpriors.client.types import StoreInfo


def health_call(path: str) -> Call[dict[str, Any]]:
    return Call("GET", path, wire.json_body)


def info_call() -> Call[StoreInfo]:
    return Call("GET", "/v1/info", lambda r: wire.known_fields(StoreInfo, r))


def metrics_call() -> Call[str]:
    return Call("GET", "/metrics", lambda r: r.text, headers={"Accept": "text/plain"})


class Status(SyncAPI):
    def health(self) -> dict[str, Any]:
        """The process answers (GET /healthz); says nothing of the database."""
        return self._send(health_call("/healthz"))

    def ready(self) -> dict[str, Any]:
        """Raises ServiceUnavailableError (503) when the database is unreachable or not migrated."""
        return self._send(health_call("/readyz"))

    def info(self) -> StoreInfo:
        """The store's database, schema revision, auth state and workers."""
        return self._send(info_call())

    def metrics(self) -> str:
        """The Prometheus text of /metrics."""
        return self._send(metrics_call())


class AsyncStatus(AsyncAPI):
    async def health(self) -> dict[str, Any]:
        """The process answers (GET /healthz); says nothing of the database."""
        return await self._send(health_call("/healthz"))

    async def ready(self) -> dict[str, Any]:
        """Raises ServiceUnavailableError (503) when the database is unreachable or not migrated."""
        return await self._send(health_call("/readyz"))

    async def info(self) -> StoreInfo:
        """The store's database, schema revision, auth state and workers."""
        return await self._send(info_call())

    async def metrics(self) -> str:
        """The Prometheus text of /metrics."""
        return await self._send(metrics_call())
