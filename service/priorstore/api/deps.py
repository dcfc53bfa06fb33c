"""Typed dependencies, so a route reads like its signature.

They are all `async def`: FastAPI runs a plain `def` dependency in the thread pool, and three
thread hand-offs per request cost more than the whole of a small look-up.
"""

from typing import Annotated

from fastapi import Depends, Header, Request
from sqlalchemy import Engine

from ..errors import InvalidInput
from ..settings import Limits
from .write_process import CHILD_BODY_BYTES, Body, BodyPieces


async def get_engine(request: Request) -> Engine:
    return request.app.state.engine


async def get_limits(request: Request) -> Limits:
    return request.app.state.limits


async def get_idempotency_key(
    idempotency_key: Annotated[
        str | None,
        Header(
            alias="Idempotency-Key",
            description="Retries with the same key and body count once.",
        ),
    ] = None,
) -> str | None:
    if idempotency_key is None:
        return None
    if not 1 <= len(idempotency_key) <= 256 or not idempotency_key.isprintable():
        raise InvalidInput("Idempotency-Key must be 1..256 printable characters")
    return idempotency_key


async def read_body(request: Request) -> bytes:
    """The raw body; its size limit is enforced as it streams, by `limits.RequestLimits`."""
    return await request.body()


async def read_write_body(request: Request) -> Body:
    """A write's raw body: joined when it is small, as the pieces it arrived in when the write
    process will take it (`write_process.BodyPieces`)."""
    pieces: list[bytes] = []
    async for piece in request.stream():
        if piece:
            pieces.append(piece)
    body = BodyPieces(pieces)
    return body if body.size > CHILD_BODY_BYTES else body.joined()


EngineDep = Annotated[Engine, Depends(get_engine)]
LimitsDep = Annotated[Limits, Depends(get_limits)]
IdempotencyKeyDep = Annotated[str | None, Depends(get_idempotency_key)]
BodyDep = Annotated[bytes, Depends(read_body)]
WriteBodyDep = Annotated[Body, Depends(read_write_body)]
