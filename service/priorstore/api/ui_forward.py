"""The dashboard's pages, forwarded to the process that draws them.

`priorstore serve` runs the dashboard in a process of its own beside the API's workers
(`ops.dashboard_process`), so that loading a domain's whole table and summarising a million
observations never holds a worker's GIL while it answers learners. A worker forwards every
`/ui` request (and `/`) to that process over a Unix socket and its answer back, unchanged:
the same pages, cookies, redirects and Content-Security-Policy, on the API's own port.
"""

import asyncio
import time

import httpx
from fastapi import FastAPI, Request, Response

from ..errors import ServiceUnavailable

#: How long a page waits for a dashboard process that is starting (or restarting).
START_WAIT_SECONDS = 15.0
#: How long a page may take (a past version's figures before its checkpoints are built).
PAGE_SECONDS = 120.0
# Headers that describe one connection, not the message (RFC 9110 7.6.1), and those the
# forwarder sets itself.
NOT_FORWARDED = {
    "connection",
    "keep-alive",
    "proxy-connection",
    "te",
    "trailer",
    "transfer-encoding",
    "upgrade",
    "content-length",
    "accept-encoding",  # httpx would decode a compressed answer: none is asked for
    "content-encoding",
    "x-forwarded-proto",
    "x-forwarded-for",
    "x-request-id",
    "date",  # the worker's server sends its own
    "server",
}
METHODS = ["GET", "HEAD", "POST"]


def mount(app: FastAPI, socket_path: str) -> None:
    """Forward `/`, `/ui` and everything under it to the dashboard process at `socket_path`."""
    client = httpx.AsyncClient(
        transport=httpx.AsyncHTTPTransport(uds=socket_path),
        base_url="http://dashboard",
        timeout=httpx.Timeout(PAGE_SECONDS, connect=1.0),
    )
    app.state.ui_forwarder = client

    async def forward(request: Request) -> Response:
        headers = [(k, v) for k, v in request.headers.items() if k.lower() not in NOT_FORWARDED]
        headers.append(("x-forwarded-proto", request.url.scheme))
        if request.client is not None:
            headers.append(("x-forwarded-for", request.client.host))
        # The path and query as the caller sent them, escapes and all: the page parses them.
        target = request.scope.get("raw_path") or request.url.path.encode()
        if request.scope["query_string"]:
            target += b"?" + request.scope["query_string"]
        url = httpx.URL("http://dashboard", raw_path=target)
        outgoing = client.build_request(request.method, url, headers=headers, content=await request.body())
        try:
            answer = await _sent(client, outgoing)
        except httpx.HTTPError as exc:
            raise ServiceUnavailable("the dashboard is not answering; the API is") from exc
        response = Response(answer.content, answer.status_code)  # its own header: the length
        if request.method == "HEAD":  # no body, and the length a GET's would have
            response.raw_headers = [(b"content-length", answer.headers.get("content-length", "0").encode())]
        response.raw_headers += [
            (k.encode("latin-1"), v.encode("latin-1"))
            for k, v in answer.headers.multi_items()
            if k.lower() not in NOT_FORWARDED
        ]
        return response

    for path in ("/", "/ui", "/ui/{rest:path}"):
        app.add_api_route(path, forward, methods=METHODS, include_in_schema=False)


async def close(app: FastAPI) -> None:
    await app.state.ui_forwarder.aclose()


async def _sent(client: httpx.AsyncClient, request: httpx.Request) -> httpx.Response:
    """The dashboard's answer; a process that is not listening yet is waited for a while."""
    deadline = time.monotonic() + START_WAIT_SECONDS
    while True:
        try:
            return await client.send(request)
        except (httpx.ConnectError, httpx.ConnectTimeout):
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)
