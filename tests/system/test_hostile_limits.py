"""Refused before read: keys, sizes, URLs and slow bodies are checked before a body costs anything.

Each test talks to a real `priorstore serve` over raw sockets where it matters what the server
does before the body has arrived: a refusal must come back while the body is still unsent.
"""

import json
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from actionpriors import PriorClient
from priorstore.app import create_app
from priorstore.settings import Settings

from ..support import PRIORSTORE, Server, rss_kib

BIG = 128 * 1024 * 1024
BODY_ROUTES = [
    "/v1/domains",
    "/v1/keys",
    "/v1/domains/maze/priors/query",
    "/v1/domains/maze/q-functions",
    "/v1/domains/maze/trajectories",
    "/v1/import",
]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Server, str]]:
    """A store that requires keys, with one admin key and a domain `maze`."""
    folder = tmp_path_factory.mktemp("hostile-limits")
    url = f"sqlite:///{folder / 'store.sqlite'}"
    created = subprocess.run(
        [str(PRIORSTORE), "keys", "create", "--role", "admin", "--database-url", url],
        capture_output=True,
        text=True,
        check=True,
    )
    key = created.stdout.strip()
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("BODY_READ_TIMEOUT_SECONDS", "1")
        patch.setenv("BODY_TOTAL_TIMEOUT_SECONDS", "2")
        patch.setenv("HEADER_READ_TIMEOUT_SECONDS", "1")
        running = Server(url, folder / "server.log")
    try:
        with httpx.Client(base_url=running.base_url, headers={"Authorization": f"Bearer {key}"}) as http:
            assert http.post("/v1/domains", json={"name": "maze", "actions": list("NSEW")}).status_code == 201
        yield running, key
    finally:
        running.stop()


def _raw_request(port: int, head: str, timeout: float = 5.0) -> tuple[socket.socket, bytes]:
    """Send a request head only, and read what the server answers before any body is sent."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    sock.sendall(head.encode())
    answer = b""
    while b"\r\n\r\n" not in answer or len(answer) < answer.index(b"\r\n\r\n") + 4 + _length(answer):
        chunk = sock.recv(65536)
        if not chunk:
            break
        answer += chunk
    return sock, answer


def _length(answer: bytes) -> int:
    for line in answer.split(b"\r\n"):
        if line.lower().startswith(b"content-length:"):
            return int(line.split(b":", 1)[1])
    return 0


def _status_and_error(answer: bytes) -> tuple[int, dict]:
    head, _, body = answer.partition(b"\r\n\r\n")
    status = int(head.split(b" ", 2)[1])
    error = json.loads(body)["error"]
    assert set(error) == {"type", "message", "details"}
    return status, error


def _head(path: str, *headers: str, method: str = "POST") -> str:
    lines = [f"{method} {path} HTTP/1.1", "Host: 127.0.0.1", "Content-Type: application/json", *headers]
    return "\r\n".join(lines) + "\r\n\r\n"


@pytest.mark.parametrize("path", BODY_ROUTES)
def test_a_body_without_a_key_is_401_before_a_byte_of_it_is_sent(
    server: tuple[Server, str], path: str
) -> None:
    running, _ = server
    sock, answer = _raw_request(running.port, _head(path, f"Content-Length: {BIG}"))
    sock.close()
    status, error = _status_and_error(answer)
    assert (status, error["type"]) == (401, "unauthorized")


@pytest.mark.parametrize("path", BODY_ROUTES)
def test_a_body_declared_past_the_limit_is_413_before_it_is_sent(
    server: tuple[Server, str], path: str
) -> None:
    running, key = server
    sock, answer = _raw_request(
        running.port, _head(path, f"Content-Length: {BIG}", f"Authorization: Bearer {key}")
    )
    sock.close()
    status, error = _status_and_error(answer)
    assert (status, error["type"]) == (413, "payload_too_large")
    assert error["details"] == {"max_body_bytes": 64 * 1024 * 1024}


def test_healthz_answers_within_100_ms_while_a_128_mib_body_without_a_key_is_sent(
    server: tuple[Server, str],
) -> None:
    running, _ = server
    rss_before = rss_kib(running.process.pid)
    sock = socket.create_connection(("127.0.0.1", running.port), timeout=30)
    sock.sendall(_head("/v1/domains", f"Content-Length: {BIG}").encode())

    def send_body() -> None:
        chunk = b" " * (1 << 20)
        try:
            for _ in range(BIG >> 20):
                sock.sendall(chunk)
        except OSError:
            pass  # the server answered and closed: the rest is never read

    sender = threading.Thread(target=send_body)
    sender.start()
    slowest = 0.0
    with httpx.Client(base_url=running.base_url) as http:
        http.get("/healthz")
        for _ in range(20):
            start = time.perf_counter()
            assert http.get("/healthz").status_code == 200
            slowest = max(slowest, time.perf_counter() - start)
    status, _ = _status_and_error(sock.recv(65536))
    sock.close()
    sender.join(timeout=30)
    assert status == 401
    assert slowest < 0.1
    assert rss_kib(running.process.pid) - rss_before < 32 * 1024


def test_a_streamed_body_past_the_limit_is_cut_off_without_being_kept(server: tuple[Server, str]) -> None:
    """No Content-Length: the layer counts the chunks and stops at the limit."""
    running, key = server
    rss_before = rss_kib(running.process.pid)
    chunk = b"x" * (1 << 20)

    def body() -> Iterator[bytes]:
        yield b'{"observations": ["'
        for _ in range(80):
            yield chunk

    with httpx.Client(base_url=running.base_url, headers={"Authorization": f"Bearer {key}"}) as http:
        try:
            response = http.post("/v1/domains/maze/priors/query", content=body())
            assert response.status_code == 413
            assert response.json()["error"]["type"] == "payload_too_large"
        except httpx.WriteError:
            pass  # the server may close before the client has finished writing
        assert http.get("/v1/domains/maze").status_code == 200
    assert rss_kib(running.process.pid) - rss_before < 160 * 1024


def test_an_over_long_url_is_414_in_the_error_shape(server: tuple[Server, str]) -> None:
    running, key = server
    with httpx.Client(base_url=running.base_url, headers={"Authorization": f"Bearer {key}"}) as http:
        response = http.get("/v1/domains/maze/priors", params={"obs": "k" * 10_000})
        assert response.status_code == 414
        assert response.json()["error"]["type"] == "uri_too_long"
        assert http.get("/v1/domains/maze/priors", params={"obs": "k"}).status_code == 200


def test_oversized_headers_are_431_in_the_error_shape(server: tuple[Server, str]) -> None:
    running, key = server
    headers = {"Authorization": f"Bearer {key}", "X-Padding": "p" * 20_000}
    with httpx.Client(base_url=running.base_url) as http:
        response = http.get("/v1/domains/maze", headers=headers)
        assert response.status_code == 431
        assert response.json()["error"]["type"] == "headers_too_large"


def test_a_client_that_stops_sending_its_body_gets_408(server: tuple[Server, str]) -> None:
    running, key = server
    head = _head("/v1/domains/maze/priors/query", "Content-Length: 100", f"Authorization: Bearer {key}")
    sock, answer = _raw_request(running.port, head + '{"observ', timeout=10)
    sock.close()
    status, error = _status_and_error(answer)
    assert (status, error["type"]) == (408, "request_timeout")


def test_a_body_trickled_in_a_byte_at_a_time_is_cut_off_at_the_total_bound(
    server: tuple[Server, str],
) -> None:
    """Each byte comes well within the gap bound (1 s), yet the whole body is bounded (2 s)."""
    running, key = server
    head = _head("/v1/domains/maze/priors/query", "Content-Length: 1000", f"Authorization: Bearer {key}")
    # A byte every 0.1 s (the receive timeout): far inside the gap bound even on a busy machine.
    sock = socket.create_connection(("127.0.0.1", running.port), timeout=0.1)
    sock.sendall(head.encode())
    answer, started = b"", time.monotonic()
    with sock:
        while time.monotonic() - started < 8 and b"\r\n\r\n" not in answer:
            try:
                sock.sendall(b" ")
                answer += sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                break
        sock.settimeout(5)  # the rest of the answer, however slow the machine
        while len(answer) < answer.find(b"\r\n\r\n") + 4 + _length(answer):
            answer += sock.recv(65536)
    assert answer, "the trickled body was never cut off"
    status, error = _status_and_error(answer)
    assert (status, error["type"]) == (408, "request_timeout")
    assert error["details"] == {"body_total_timeout_seconds": 2.0}
    assert b"connection: close" in answer.lower()


def test_the_domain_list_comes_in_pages_and_the_sdk_walks_them(tmp_path: Path) -> None:
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'store.sqlite'}", access_log=False)
    with TestClient(create_app(settings)) as http:
        names = [f"d{i:03d}" for i in range(25)]
        for name in reversed(names):
            assert http.post("/v1/domains", json={"name": name, "actions": ["a", "b"]}).status_code == 201
        first = http.get("/v1/domains", params={"limit": 10}).json()
        assert [d["name"] for d in first["domains"]] == names[:10] and first["next_after"] == "d009"
        last = http.get("/v1/domains", params={"limit": 10, "after": "d019"}).json()
        assert [d["name"] for d in last["domains"]] == names[20:] and last["next_after"] is None
        assert http.get("/v1/domains", params={"limit": 1001}).status_code == 422
        with PriorClient(base_url="http://testserver", http_client=http) as store:
            assert [d.name for d in store.list_domains(page_size=7)] == names


def test_a_request_head_that_does_not_arrive_in_time_gets_408(server: tuple[Server, str]) -> None:
    running, _ = server
    sock = socket.create_connection(("127.0.0.1", running.port), timeout=10)
    sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")  # and then nothing
    started = time.perf_counter()
    answer = b""
    while chunk := sock.recv(65536):
        answer += chunk
    sock.close()
    status, error = _status_and_error(answer)
    assert (status, error["type"]) == (408, "request_timeout")
    assert time.perf_counter() - started < 5
    assert answer.endswith(b"}\n")  # one JSON line, as every answer


def test_a_head_without_end_is_cut_off_with_431(server: tuple[Server, str]) -> None:
    running, _ = server
    sock = socket.create_connection(("127.0.0.1", running.port), timeout=10)
    sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Endless: ")
    answer = b""
    try:
        for _ in range(64):
            sock.sendall(b"x" * 4096)
    except OSError:
        pass  # closed by the server once the head passed its cap
    while chunk := sock.recv(65536):
        answer += chunk
    sock.close()
    status, error = _status_and_error(answer)
    assert (status, error["type"]) == (431, "headers_too_large")
