"""Transfer: a domain's whole ledger out of one store (export) and into another (import)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from actionpriors.client import wire
from actionpriors.client.transport import JSON_CONTENT, AsyncAPI, Call, SyncAPI
from actionpriors.client.types import ImportResult


def export_domain_call(name: str) -> Call[dict[str, Any]]:
    return Call("GET", f"/v1/domains/{name}/export", wire.json_body)


def import_domain_call(document: Mapping[str, Any] | bytes) -> Call[ImportResult]:
    """Importing is idempotent by contribution uid, so no Idempotency-Key is needed."""
    content = document if isinstance(document, bytes) else wire.json_bytes(document)
    parse = lambda r: wire.known_fields(ImportResult, r)  # noqa: E731
    return Call("POST", "/v1/import", parse, None, content, JSON_CONTENT)


class Transfer(SyncAPI):
    def export_domain(self, name: str) -> dict[str, Any]:
        """A domain's whole ledger as a JSON document, for `import_domain` on another store."""
        return self._send(export_domain_call(name))

    def import_domain(self, document: Mapping[str, Any] | bytes) -> ImportResult:
        """Merge an export; contributions the store already has are not counted again (admin)."""
        return self._send(import_domain_call(document))


class AsyncTransfer(AsyncAPI):
    async def export_domain(self, name: str) -> dict[str, Any]:
        """A domain's whole ledger as a JSON document, for `import_domain` on another store."""
        return await self._send(export_domain_call(name))

    async def import_domain(self, document: Mapping[str, Any] | bytes) -> ImportResult:
        """Merge an export; contributions the store already has are not counted again (admin)."""
        return await self._send(import_domain_call(document))
