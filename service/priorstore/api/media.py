"""Media types: the one check of every route that reads a body (anything else is a clear
415), and the choice between a JSON and an npz answer from a request's Accept header.

FastAPI would try to validate a form-encoded or text body as the JSON model and answer a
vague 422; this runs before the body is validated. A body sent with no content type at all
is read as JSON, as FastAPI does.
"""

from fastapi import Depends, Request
from fastapi.params import Depends as DependsParam

from ..errors import NotAcceptable
from .payloads import JSON_MEDIA_TYPE, NPZ_MEDIA_TYPE, require_media_type

#: The answers a prior query offers, by the format name the code uses; JSON first: the
#: default, and the choice when a client accepts both alike.
ANSWERS = {"json": JSON_MEDIA_TYPE, "npz": NPZ_MEDIA_TYPE}


def accepts(*media_types: str) -> DependsParam:
    async def check(request: Request) -> None:
        require_media_type(request.headers.get("content-type"), media_types)

    return Depends(check)


JSON_ONLY = accepts(JSON_MEDIA_TYPE)


def answer_format(accept: str | None) -> str:
    """ "json" or "npz", the answer `accept` (an Accept header) prefers (RFC 9110, 12.5.1):
    the highest quality, then the more specific range (`application/x-npz` over `*/*`), then
    JSON. No header, `*/*` (plain curl) and a browser's get JSON; a header that accepts neither is a 406,
    in the error shape (an error's body is always JSON). A range that does not parse
    matches nothing."""
    if accept is None or not accept.strip():  # an empty header is read as none, as most servers do
        return "json"
    ranked = [
        (*_preference(accept, media_type), -i, name) for i, (name, media_type) in enumerate(ANSWERS.items())
    ]
    quality, _, _, name = max(ranked)
    if quality <= 0:
        raise NotAcceptable(
            "this answer is JSON or npz: the Accept header allows neither",
            details={"available": list(ANSWERS.values())},
        )
    return name


def _preference(accept: str, media_type: str) -> tuple[float, int]:
    """The quality `accept` gives `media_type` and how specific its matching range is (2: the
    type itself, 1: `type/*`, 0: `*/*`); (0, -1) when no range matches."""
    best = (0.0, -1)
    kind = media_type.split("/", 1)[0]
    for part in accept.split(","):
        range_, *parameters = (piece.strip() for piece in part.split(";"))
        range_ = range_.lower()
        specificity = {media_type: 2, f"{kind}/*": 1, "*/*": 0}.get(range_)
        quality = _quality(parameters)
        if specificity is not None and quality is not None and specificity > best[1]:
            best = (quality, specificity)
    return best


def _quality(parameters: list[str]) -> float | None:
    """A range's q (1 when absent), or None when it is not a number in 0..1."""
    for parameter in parameters:
        name, _, value = parameter.partition("=")
        if name.strip().lower() == "q":
            try:
                quality = float(value.strip())
            except ValueError:
                return None
            return quality if 0 <= quality <= 1 else None
    return 1.0
