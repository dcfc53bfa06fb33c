"""SIGTERM: the request in flight finishes (within --graceful-timeout), new connections are refused.

The slow request is a real submission whose body the client streams over about two seconds,
so SIGTERM is certain to arrive while the server is still reading it.
"""

import json
import signal
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from priorstore.api import writes
from priorstore.ops.export_format import DomainIn
from priorstore.store.db import make_engine
from priorstore.store.migrate import upgrade_to_head

from ..support import Server, all_contributions, verify_cli

DOMAIN = "maze"
ROWS = 20_000


def slow_body(seconds: float, pieces: int = 20) -> Iterator[bytes]:
    body = json.dumps(
        {"observations": [f"o{i % 97}" for i in range(ROWS)], "q": [[0, 0, 1, 0]] * ROWS, "label": "slow"}
    ).encode()
    size = -(-len(body) // pieces)
    for start in range(0, len(body), size):
        yield body[start : start + size]
        time.sleep(seconds / pieces)


def refuses_connections(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1):
            return False
    except OSError:
        return True


@pytest.fixture
def store(tmp_path: Path) -> str:
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    upgrade_to_head(url)
    engine = make_engine(url)
    writes.create_domain(engine, DomainIn(name=DOMAIN, actions=list("NSEW")), 1024, None)
    engine.dispose()
    return url


class SlowSubmission(threading.Thread):
    def __init__(self, base_url: str, seconds: float) -> None:
        super().__init__(daemon=True)
        self.base_url, self.seconds = base_url, seconds
        self.response: httpx.Response | None = None
        self.error: Exception | None = None
        self.started = threading.Event()

    def run(self) -> None:
        def body() -> Iterator[bytes]:
            for piece in slow_body(self.seconds):
                self.started.set()
                yield piece

        try:
            with httpx.Client(base_url=self.base_url, timeout=60) as http:
                self.response = http.post(
                    f"/v1/domains/{DOMAIN}/q-functions",
                    content=body(),
                    headers={"Content-Type": "application/json", "Idempotency-Key": "slow"},
                )
        except httpx.TransportError as exc:
            self.error = exc


def test_sigterm_lets_the_request_in_flight_finish_and_refuses_new_ones(store: str, tmp_path: Path) -> None:
    server = Server(store, tmp_path / "server.log", "--graceful-timeout", "20")
    slow = SlowSubmission(server.base_url, seconds=2.0)
    slow.start()
    assert slow.started.wait(10)
    time.sleep(0.3)
    server.terminate()
    signalled = time.monotonic()
    time.sleep(0.3)
    assert refuses_connections(server.port)  # the listening socket closed at once
    slow.join(timeout=60)
    exit_code = server.process.wait(timeout=30)
    took = time.monotonic() - signalled

    assert slow.error is None, slow.error
    assert slow.response is not None and slow.response.status_code == 201, slow.response
    # uvicorn finishes its shutdown, then re-raises the SIGTERM it caught, so the exit status
    # says "terminated"; the log shows the shutdown ran to its end (kill -9 would leave no line).
    assert exit_code in (0, -signal.SIGTERM)
    assert "Finished server process" in server.log()
    assert took < 20

    restarted = Server(store, tmp_path / "server.log")
    with httpx.Client(base_url=restarted.base_url) as http:
        assert [c["label"] for c in all_contributions(http, DOMAIN)] == ["slow"]
        assert http.get(f"/v1/domains/{DOMAIN}").json()["version"] == 1
    restarted.stop()


def test_the_graceful_timeout_bounds_the_wait_and_an_unfinished_request_changes_nothing(
    store: str, tmp_path: Path
) -> None:
    server = Server(store, tmp_path / "server.log", "--graceful-timeout", "1")
    slow = SlowSubmission(server.base_url, seconds=8.0)
    slow.start()
    assert slow.started.wait(10)
    time.sleep(0.3)
    server.terminate()
    signalled = time.monotonic()
    server.process.wait(timeout=30)
    took = time.monotonic() - signalled
    slow.join(timeout=60)

    assert took < 6  # about the timeout, not the 8 s the body would have taken
    assert slow.response is None or slow.response.status_code >= 500
    restarted = Server(store, tmp_path / "server.log")
    with httpx.Client(base_url=restarted.base_url) as http:
        assert all_contributions(http, DOMAIN) == []
        assert http.get(f"/v1/domains/{DOMAIN}").json()["version"] == 0
    restarted.stop()
    assert verify_cli(store).returncode == 0
