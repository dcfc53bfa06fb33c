"""The one media-type check of every route that reads a body: anything else is a clear 415.

FastAPI would try to validate a form-encoded or text body as the JSON model and answer a
vague 422; this runs before the body is validated. A body sent with no content type at all
is read as JSON, as FastAPI does.
"""

from fastapi import Depends, Request
from fastapi.params import Depends as DependsParam

from .payloads import JSON_MEDIA_TYPE, require_media_type


def accepts(*media_types: str) -> DependsParam:
    async def check(request: Request) -> None:
        require_media_type(request.headers.get("content-type"), media_types)

    return Depends(check)


JSON_ONLY = accepts(JSON_MEDIA_TYPE)
