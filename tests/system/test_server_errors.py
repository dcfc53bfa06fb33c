"""A route that fails unexpectedly answers 500 in the error shape and says `Connection: close`.

uvicorn closes a connection after an unhandled error; without the header a keep-alive client
sends its next request into the closed socket and gets a reset. No route fails on purpose,
so the failure is injected: one extra route that raises, on the real app under real uvicorn.
"""

import json
import socket
import threading
import time
from collections.abc import Iterator

import httpx
import pytest
import uvicorn

from priorstore.app import create_app
from priorstore.settings import Settings

from ..support import free_port


@pytest.fixture
def server(tmp_path) -> Iterator[int]:
    app = create_app(Settings(database_url=f"sqlite:///{tmp_path / 'store.sqlite'}", access_log=False))

    async def broken() -> None:
        raise RuntimeError("a bug")

    app.add_api_route("/broken", broken)
    port = free_port()
    served = uvicorn.Server(uvicorn.Config(app, port=port, log_level="critical", lifespan="on"))
    thread = threading.Thread(target=served.run)
    thread.start()
    deadline = time.monotonic() + 30
    while not served.started and time.monotonic() < deadline:
        time.sleep(0.02)
    try:
        yield port
    finally:
        served.should_exit = True
        thread.join(timeout=30)


def test_a_500_closes_the_connection_and_says_so(server: int) -> None:
    with socket.create_connection(("127.0.0.1", server), timeout=10) as sock:
        sock.sendall(b"GET /broken HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: keep-alive\r\n\r\n")
        answer = b""
        while chunk := sock.recv(65536):  # the server closes after the answer
            answer += chunk
    head, _, body = answer.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 500")
    assert b"connection: close" in head.lower()
    assert json.loads(body)["error"]["type"] == "internal_error"


def test_a_keep_alive_client_goes_on_after_a_500(server: int) -> None:
    with httpx.Client(base_url=f"http://127.0.0.1:{server}") as http:
        for _ in range(3):
            assert http.get("/broken").status_code == 500
            assert http.get("/healthz").status_code == 200
