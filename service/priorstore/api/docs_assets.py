"""The ReDoc bundle without its one load from another origin (a logo image on a CDN), so the
docs pages fetch nothing from outside the store: they work offline and tell no one they ran."""

from functools import cache
from pathlib import Path

import fastapi_offline
from starlette.requests import Request
from starlette.responses import Response
from starlette.routing import Route

BUNDLE = "redoc.standalone.js"
CDN_LOGO = b'src:"https://cdn.redoc.ly/redoc/logo-mini.svg"'


@cache
def _bundle() -> bytes:
    """An empty `src` fails at once, and ReDoc then leaves its footer logo out."""
    bundle = (Path(fastapi_offline.__file__).parent / "static" / BUNDLE).read_bytes()
    return bundle.replace(CDN_LOGO, b'src:""')


async def _redoc_bundle(_: Request) -> Response:
    return Response(
        _bundle(), media_type="text/javascript", headers={"Cache-Control": "public, max-age=3600"}
    )


def redoc_bundle_route(static_url: str = "/static-offline-docs") -> Route:
    """Matched before fastapi-offline's static mount, which serves the bundle as shipped."""
    return Route(f"{static_url}/{BUNDLE}", _redoc_bundle, methods=["GET", "HEAD"])
