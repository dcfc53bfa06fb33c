"""Bearer-key checks as typed dependencies: a route names the role it needs."""

from typing import Annotated

from fastapi import Depends, Request

from ..errors import Forbidden, Unauthorized
from ..store.api_keys import KeyInfo
from .key_cache import KeyCache


def _bearer(request: Request) -> str | None:
    header = request.headers.get("authorization")
    if header is None:
        return None
    scheme, _, token = header.partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise Unauthorized("the Authorization header must be `Bearer <key>`")
    return token.strip()


def authenticate(request: Request) -> KeyInfo | None:
    """The caller's key (None while the store needs none); a missing or unknown key is a 401.

    The request-limits layer calls this before any body is read and keeps the answer in the
    request's state, so the route's role check costs no second look-up.
    """
    cache: KeyCache = request.app.state.key_cache
    if not (request.app.state.settings.require_auth or cache.auth_enabled()):
        return None
    key = _bearer(request)
    if key is None:
        raise Unauthorized("this store requires an API key: send `Authorization: Bearer <key>`")
    info = cache.lookup(key)
    if info is None:
        raise Unauthorized("the API key is not valid or has been revoked")
    return info


async def authenticate_async(request: Request) -> KeyInfo | None:
    """`authenticate` for the event loop (the request-limits layer): the cache's misses are
    looked up on its own thread and connection, never on the loop nor behind the pool."""
    cache: KeyCache = request.app.state.key_cache
    if not (request.app.state.settings.require_auth or await cache.auth_enabled_async()):
        return None
    key = _bearer(request)
    if key is None:
        raise Unauthorized("this store requires an API key: send `Authorization: Bearer <key>`")
    info = await cache.lookup_async(key)
    if info is None:
        raise Unauthorized("the API key is not valid or has been revoked")
    return info


def check_role(request: Request, role: str) -> KeyInfo | None:
    state = request.scope.get("state", {})
    info = state["api_key"] if "api_key" in state else authenticate(request)
    if info is None:
        return None
    domain = request.path_params.get("name")
    if not info.allows(role, domain):
        raise Forbidden(
            f"this key ({info.role}, domain {info.domain or 'any'}) may not do this",
            details={"needs": role, "domain": domain},
        )
    return info


def requires(role: str):
    # Inline, not in a thread: the cache answers most calls without touching the database.
    async def dependency(request: Request) -> KeyInfo | None:
        return check_role(request, role)

    return Depends(dependency)


ReaderDep = Annotated[KeyInfo | None, requires("reader")]
WriterDep = Annotated[KeyInfo | None, requires("writer")]
AdminDep = Annotated[KeyInfo | None, requires("admin")]


def require_domain_scope(key: KeyInfo | None, domain: str) -> None:
    """For routes whose domain is in the body rather than the path."""
    if key is not None and key.domain is not None and key.domain != domain:
        raise Forbidden(f"this key is limited to domain {key.domain!r}", details={"domain": domain})


def require_unscoped(key: KeyInfo | None) -> None:
    if key is not None and key.domain is not None:
        raise Forbidden("managing keys needs an admin key that is not limited to one domain")
