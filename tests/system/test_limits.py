"""Limits and strictness: each refusal is a clear 4xx in the one error shape, and changes nothing.

One app runs with every limit set small (body bytes, rows per submission, key length, actions
per domain); a request just inside each limit is accepted, one just past it is refused. An npz
is judged by its headers before it is unpacked: a real server refuses a zip bomb and barely grows.

Refused before read: on a real `priorstore serve`, keys, sizes, URLs and slow bodies are checked
before a body costs anything. Those tests talk over raw sockets where it matters what the server
does before the body has arrived: a refusal must come back while the body is still unsent.
"""

import io
import json
import socket
import subprocess
import threading
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.settings import Settings

from ..support import PRIORSTORE, Server, rss_kib

DOMAIN = "maze"
MAX_BODY = 20_000
MAX_ROWS = 10
MAX_KEY = 8
MAX_ACTIONS = 4
Q = f"/v1/domains/{DOMAIN}/q-functions"
T = f"/v1/domains/{DOMAIN}/trajectories"
NPZ = {"Content-Type": "application/x-npz"}
JSON = {"Content-Type": "application/json"}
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
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(
        database_url=f"sqlite:///{tmp_path_factory.mktemp('limits') / 'store.sqlite'}",
        max_body_bytes=MAX_BODY,
        max_rows_per_submission=MAX_ROWS,
        max_key_length=MAX_KEY,
        max_actions=MAX_ACTIONS,
        access_log=False,
    )
    with TestClient(create_app(settings)) as http:
        assert http.post("/v1/domains", json={"name": DOMAIN, "actions": list("NSEW")}).status_code == 201
        yield http


def state(http: TestClient) -> tuple[Any, ...]:
    domain = http.get(f"/v1/domains/{DOMAIN}").json()
    names = [d["name"] for d in http.get("/v1/domains").json()["domains"]]
    return domain["version"], domain["n_contributions"], domain["n_observations"], names


def refused(http: TestClient, status: int, error_type: str, method: str, path: str, **kwargs: Any) -> dict:
    """Send a request that must be refused; check the status, the error shape, and no change."""
    before = state(http)
    response = http.request(method, path, **kwargs)
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"} and set(body["error"]) == {"type", "message", "details"}
    assert body["error"]["type"] == error_type and body["error"]["message"]
    assert state(http) == before
    return body["error"]


def q_body(rows: int, key: str = "k") -> dict:
    return {"observations": [f"{key}{i % 3}"[:MAX_KEY] for i in range(rows)], "q": [[1, 0, 0, 0]] * rows}


def npz(**arrays: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


# Body size.


@pytest.mark.parametrize(
    ("path", "payload"),
    [
        (Q, {"observations": ["k"], "q": [[1, 0, 0, 0]], "label": "x" * 256, "pad": "y" * MAX_BODY}),
        (T, {"trajectories": [[{"obs": "k", "action": 0}]], "label": "x" * MAX_BODY}),
        ("/v1/domains", {"name": "big", "actions": ["a", "b"], "description": "x" * MAX_BODY}),
        (f"/v1/domains/{DOMAIN}/priors/query", {"observations": ["k"] * MAX_BODY}),
        ("/v1/keys", {"role": "reader", "label": "x" * MAX_BODY}),
        ("/v1/import", {"format": "x" * MAX_BODY}),
    ],
    ids=["q-functions", "trajectories", "domains", "priors-query", "keys", "import"],
)
def test_a_body_past_the_limit_is_413(client: TestClient, path: str, payload: dict) -> None:
    error = refused(client, 413, "payload_too_large", "POST", path, json=payload)
    assert error["details"] == {"max_body_bytes": MAX_BODY}


def test_a_streamed_body_without_length_is_cut_off_at_the_limit(client: TestClient) -> None:
    chunks = [b'{"observations": ["k"], "q": [[1, 0, 0, 0]], "label": "'] + [b"x" * 1000] * 30 + [b'"}']
    refused(
        client,
        413,
        "payload_too_large",
        "POST",
        Q,
        content=iter(chunks),
        headers=JSON,
    )


def test_an_npz_body_past_the_limit_is_413(client: TestClient) -> None:
    body = npz(obs=np.array([f"k{i % 3}" for i in range(2000)]), q=np.ones((2000, 4)))
    assert len(body) > MAX_BODY
    refused(
        client,
        413,
        "payload_too_large",
        "POST",
        Q,
        content=body,
        headers=NPZ,
    )


def test_the_body_limit_defaults_to_64_mib_and_is_configurable(monkeypatch: pytest.MonkeyPatch) -> None:
    assert Settings().max_body_bytes == 64 * 1024 * 1024
    monkeypatch.setenv("MAX_BODY_BYTES", "1234")
    monkeypatch.setenv("MAX_ROWS_PER_SUBMISSION", "5")
    assert (Settings().max_body_bytes, Settings().max_rows_per_submission) == (1234, 5)


def test_a_real_server_answers_413_not_a_reset(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MAX_BODY_BYTES", str(MAX_BODY))
    server = Server(f"sqlite:///{tmp_path / 'store.sqlite'}", tmp_path / "server.log")
    try:
        with httpx.Client(base_url=server.base_url) as http:
            assert http.post("/v1/domains", json={"name": DOMAIN, "actions": list("NSEW")}).status_code == 201
            big = http.post(Q, json={"observations": ["k"] * 5000, "q": [[1, 0, 0, 0]] * 5000})
            assert big.status_code == 413 and big.json()["error"]["type"] == "payload_too_large"
            assert http.post(Q, json=q_body(3)).status_code == 201  # the server is fine afterwards
            assert http.get(f"/v1/domains/{DOMAIN}").json()["version"] == 1
    finally:
        server.stop()


# Rows per submission, key length, actions per domain: at the limit accepted, past it refused.


def test_rows_per_submission(client: TestClient) -> None:
    refused(client, 422, "invalid_input", "POST", Q, json=q_body(MAX_ROWS + 1))
    steps = [{"obs": "k", "action": 0}] * (MAX_ROWS + 1)
    refused(client, 422, "invalid_input", "POST", T, json={"trajectories": [steps]})
    over = npz(obs=np.array(["k"] * (MAX_ROWS + 1)), q=np.ones((MAX_ROWS + 1, 4)))
    refused(client, 422, "invalid_input", "POST", Q, content=over, headers=NPZ)
    before = state(client)[0]
    assert client.post(Q, json=q_body(MAX_ROWS)).status_code == 201
    assert client.post(T, json={"trajectories": [steps[:MAX_ROWS]]}).status_code == 201
    assert state(client)[0] == before + 2


def test_observation_key_length(client: TestClient) -> None:
    long_key = "k" * (MAX_KEY + 1)
    refused(client, 422, "invalid_input", "POST", Q, json={"observations": [long_key], "q": [[1, 0, 0, 0]]})
    refused(
        client, 422, "invalid_input", "POST", T, json={"trajectories": [[{"obs": long_key, "action": 0}]]}
    )
    body = npz(obs=np.array([long_key]), q=np.ones((1, 4)))
    refused(client, 422, "invalid_input", "POST", Q, content=body, headers=NPZ)
    refused(client, 422, "invalid_input", "GET", f"/v1/domains/{DOMAIN}/priors", params={"obs": long_key})
    query = {"observations": [long_key]}
    refused(client, 422, "invalid_input", "POST", f"/v1/domains/{DOMAIN}/priors/query", json=query)
    refused(client, 422, "invalid_input", "POST", Q, json={"observations": [""], "q": [[1, 0, 0, 0]]})
    assert client.post(Q, json={"observations": ["k" * MAX_KEY], "q": [[1, 0, 0, 0]]}).status_code == 201


def test_actions_per_domain(client: TestClient) -> None:
    too_many = [f"a{i}" for i in range(MAX_ACTIONS + 1)]
    refused(client, 422, "invalid_input", "POST", "/v1/domains", json={"name": "wide", "actions": too_many})
    created = client.post("/v1/domains", json={"name": "widest", "actions": too_many[:MAX_ACTIONS]})
    assert created.status_code == 201
    assert client.delete("/v1/domains/widest").status_code == 204


# Unknown fields and strict types.


@pytest.mark.parametrize(
    ("path", "payload"),
    [
        ("/v1/domains", {"name": "x", "actions": ["a", "b"], "colour": "red"}),
        (Q, {"observations": ["k"], "q": [[1, 0, 0, 0]], "wieght": 2.0}),
        (T, {"trajectories": [[{"obs": "k", "action": 0, "reward": 1}]]}),
        (T, {"trajectories": [[{"obs": "k", "action": 0}]], "mode": "presence", "extra": None}),
        (f"/v1/domains/{DOMAIN}/priors/query", {"observations": ["k"], "mode": "mean", "limit": 3}),
        ("/v1/keys", {"role": "reader", "admin": True}),
    ],
    ids=["domain", "q-function", "trajectory-step", "trajectories", "priors-query", "key"],
)
def test_unknown_fields_are_refused(client: TestClient, path: str, payload: dict) -> None:
    refused(client, 422, "invalid_input", "POST", path, json=payload)


@pytest.mark.parametrize(
    ("path", "payload"),
    [
        (Q, {"observations": ["k"], "q": [[True, False, False, False]]}),
        (Q, {"observations": ["k"], "q": [[1, 0, 0, 0]], "weight": True}),
        (Q, {"observations": ["k"], "q": [[1, 0, 0, 0]], "weight": "2"}),
        (Q, {"keys": ["k"], "obs_index": [False], "q": [[1, 0, 0, 0]]}),
        (Q, {"observations": [1], "q": [[1, 0, 0, 0]]}),
        (Q, {"observations": ["k"], "q": [["1", "0", "0", "0"]]}),
        (T, {"trajectories": [[{"obs": "k", "action": True}]]}),
        (T, {"trajectories": [[{"obs": "k", "action": 0}]], "weight": False}),
        ("/v1/domains", {"name": "x", "actions": ["a", "b"], "pseudocount": True}),
        ("/v1/domains", {"name": "x", "actions": ["a", "b"], "pseudocount": "1.0"}),
        (f"/v1/domains/{DOMAIN}/priors/query", {"observations": ["k"], "seed": True}),
        (f"/v1/domains/{DOMAIN}/priors/query", {"observations": ["k"], "seed": 1.5}),
    ],
    ids=[
        "q-bools",
        "weight-bool",
        "weight-string",
        "obs_index-bool",
        "observation-number",
        "q-strings",
        "action-bool",
        "trajectory-weight-bool",
        "pseudocount-bool",
        "pseudocount-string",
        "seed-bool",
        "seed-float",
    ],
)
def test_types_are_strict(client: TestClient, path: str, payload: dict) -> None:
    refused(client, 422, "invalid_input", "POST", path, json=payload)


def test_query_string_numbers_are_strict_too(client: TestClient) -> None:
    refused(
        client,
        422,
        "invalid_input",
        "POST",
        Q,
        params={"weight": "true"},
        content=npz(obs=np.array(["k"]), q=np.ones((1, 4))),
        headers=NPZ,
    )
    refused(
        client,
        422,
        "invalid_input",
        "GET",
        f"/v1/domains/{DOMAIN}/priors",
        params={"obs": "k", "seed": "yes"},
    )


def _bomb(rows: int, columns: int = 4) -> bytes:
    """A small npz whose `q` is a uint8 array of rows x columns zeros: it deflates ~1000x."""
    buffer = io.BytesIO()
    header = {"descr": "|u1", "fortran_order": False, "shape": (rows, columns)}
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        with archive.open("obs.npy", "w") as entry:
            np.lib.format.write_array(entry, np.array(["k"]))
        with archive.open("q.npy", "w", force_zip64=True) as entry:
            np.lib.format.write_array_header_1_0(entry, header)
            zeros = bytes(1 << 20)
            for _ in range(rows * columns >> 20):
                entry.write(zeros)
    return buffer.getvalue()


@pytest.fixture
def keyless_server(tmp_path: Path) -> Iterator[Server]:
    """A real `priorstore serve` on a fresh SQLite file, with no keys."""
    running = Server(f"sqlite:///{tmp_path / 'store.sqlite'}", tmp_path / "server.log")
    try:
        yield running
    finally:
        running.stop()


def test_an_npz_bomb_is_refused_before_it_is_unpacked(keyless_server: Server) -> None:
    """A 256 MiB uint8 `q` in a body of ~260 KiB: refused on its header, RSS barely moves."""
    bomb = _bomb(64 << 20)
    assert len(bomb) < 1 << 20
    with httpx.Client(base_url=keyless_server.base_url, timeout=60) as http:
        assert (
            http.post(
                "/v1/domains", json={"name": "maze", "actions": list("NSEW"), "pseudocount": 1.0}
            ).status_code
            == 201
        )
        http.post(Q, json={"observations": ["warm"], "q": [[1, 0, 0, 0]]})
        before = rss_kib(keyless_server.process.pid)
        response = http.post(Q, content=bomb, headers=NPZ)
        grown = rss_kib(keyless_server.process.pid) - before
        assert response.status_code == 422 and response.json()["error"]["type"] == "invalid_input"
        assert grown < 16 * 1024, f"the server grew by {grown} KiB"
        assert http.get("/v1/domains/maze").json()["version"] == 1


# Refused before read, on a real server.


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Server, str]]:
    """A store that requires keys, with one admin key and a domain `maze`."""
    folder = tmp_path_factory.mktemp("refused-before-read")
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
