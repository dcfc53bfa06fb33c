"""API keys: create, list and revoke them (an admin's key)."""

from __future__ import annotations

from typing import Literal

from actionpriors.client import wire
from actionpriors.client.transport import AsyncAPI, Call, SyncAPI, write_headers
from actionpriors.client.types import ApiKey

Role = Literal["reader", "writer", "admin"]


def create_key_call(role: str, domain: str | None, label: str) -> Call[ApiKey]:
    content = wire.json_bytes({"role": role, "domain": domain, "label": label})
    return Call("POST", "/v1/keys", wire.parse_api_key_response, None, content, write_headers())


def list_keys_call() -> Call[list[ApiKey]]:
    return Call("GET", "/v1/keys", lambda r: [wire.parse_api_key(k) for k in wire.json_body(r)["keys"]])


def revoke_key_call(prefix: str) -> Call[ApiKey]:
    return Call("DELETE", f"/v1/keys/{prefix}", wire.parse_api_key_response)


class Keys(SyncAPI):
    def create_key(self, role: Role, *, domain: str | None = None, label: str = "") -> ApiKey:
        """A new API key; `.key` is the secret, shown in this answer only (admin)."""
        return self._send(create_key_call(role, domain, label))

    def list_keys(self) -> list[ApiKey]:
        """Every key's record, without its secret (admin)."""
        return self._send(list_keys_call())

    def revoke_key(self, prefix: str) -> ApiKey:
        """Revoke the key with this prefix: it stops working with this answer (admin)."""
        return self._send(revoke_key_call(prefix))


class AsyncKeys(AsyncAPI):
    async def create_key(self, role: Role, *, domain: str | None = None, label: str = "") -> ApiKey:
        """A new API key; `.key` is the secret, shown in this answer only (admin)."""
        return await self._send(create_key_call(role, domain, label))

    async def list_keys(self) -> list[ApiKey]:
        """Every key's record, without its secret (admin)."""
        return await self._send(list_keys_call())

    async def revoke_key(self, prefix: str) -> ApiKey:
        """Revoke the key with this prefix: it stops working with this answer (admin)."""
        return await self._send(revoke_key_call(prefix))
