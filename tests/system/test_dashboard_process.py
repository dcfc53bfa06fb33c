"""`priorstore serve` draws the dashboard in one process of its own, beside its workers: the
pages come through the API's port unchanged, the process loads domains nobody has opened yet,
it is started again when it dies, and it never outlives the server."""

import os
import re
import signal
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from ..support import serving

ACTIONS = ["N", "S", "E", "W"]


def dashboards_of(server_pid: int) -> list[tuple[int, list[str]]]:
    """(pid, command line) of the server's dashboard processes, read from /proc."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            command = (entry / "cmdline").read_bytes().rstrip(b"\0").decode().split("\0")
        except (OSError, ValueError, IndexError):
            continue  # not a process, or gone
        if parent == server_pid and "priorstore.ops.dashboard_process" in command:
            found.append((int(entry.name), command))
    return found


def resource_trackers_in(session: int) -> list[int]:
    """The multiprocessing resource trackers of a session: each reports what it cleans up."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            in_session = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[3]) == session
            command = (entry / "cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue
        if in_session and b"resource_tracker" in command:
            found.append(int(entry.name))
    return found


def alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def wait_for(condition, seconds: float = 30.0, every: float = 0.1):
    deadline = time.monotonic() + seconds
    while not (found := condition()):
        assert time.monotonic() < deadline, "timed out"
        time.sleep(every)
    return found


def kept_bytes(base: str) -> int:
    page = httpx.get(f"{base}/ui", timeout=30).text
    return int(re.search(r'data-field="kept-bytes" data-bytes="(\d+)"', page).group(1))


@pytest.mark.parametrize("workers", [1, 2])
def test_the_pages_come_from_one_dashboard_process_that_loads_unopened_domains(tmp_path: Path, workers):
    with serving(f"sqlite:///{tmp_path / 's.sqlite'}", tmp_path / "log", "--workers", str(workers)) as server:
        base = server.base_url
        assert len(wait_for(lambda: dashboards_of(server.process.pid))) == 1
        with httpx.Client(base_url=base, timeout=30) as http:
            assert http.post("/v1/domains", json={"name": "maze", "actions": ACTIONS}).status_code == 201
            q = np.random.default_rng(0).normal(size=(300, 4)).tolist()
            observations = [f"k{i}" for i in range(300)]
            body = {"observations": observations, "q": q}
            assert http.post("/v1/domains/maze/q-functions", json=body).status_code == 201
            # No page of the domain was asked for: the dashboard loads it on its own.
            wait_for(lambda: kept_bytes(base) > 0)
            page = http.get("/ui/domains/maze")
            assert page.status_code == 200 and "maze" in page.text
            assert "default-src 'self'" in page.headers["content-security-policy"]
            assert len(page.headers.get_list("date")) == 1
            assert http.get("/", follow_redirects=False).headers["location"] == "/ui"
            # The query as sent, escapes and all: `k%31` is `k1`, a known key.
            escaped = http.get("/ui/domains/maze/observations?key=k%31&seed=2")
            assert escaped.status_code == 200 and 'data-known="true"' in escaped.text
            plain = http.get("/ui/domains/maze/observations", params={"key": "k1", "seed": 2})
            means = re.findall(r'data-mean="([^"]+)"', plain.text)
            assert len(means) == 4 and re.findall(r'data-mean="([^"]+)"', escaped.text) == means
            missing = http.get("/ui/domains/nowhere")
            assert missing.status_code == 404 and "text/html" in missing.headers["content-type"]
        assert len(dashboards_of(server.process.pid)) == 1
        # To the user there is one server: the dashboard's own start-up lines are not shown.
        assert "unix socket" not in server.log()
        assert server.log().count("Started server process") == workers


def test_a_dashboard_that_dies_is_started_again_and_the_api_never_waits_for_it(tmp_path: Path):
    with serving(f"sqlite:///{tmp_path / 's.sqlite'}", tmp_path / "log") as server:
        base = server.base_url
        ((first, _),) = wait_for(lambda: dashboards_of(server.process.pid))
        assert httpx.get(f"{base}/ui", timeout=30).status_code == 200
        os.kill(first, signal.SIGKILL)
        assert httpx.get(f"{base}/healthz", timeout=5).status_code == 200
        assert httpx.get(f"{base}/ui", timeout=30).status_code == 200  # waits for the new one
        ((second, _),) = dashboards_of(server.process.pid)
        assert second != first


@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_the_dashboard_never_outlives_its_server(tmp_path: Path, how):
    server_log = tmp_path / "log"
    with serving(f"sqlite:///{tmp_path / 's.sqlite'}", server_log) as server:
        ((dashboard, command),) = wait_for(lambda: dashboards_of(server.process.pid))
        folder = Path(command[-1]).parent  # the socket's
        assert folder.is_dir() and httpx.get(f"{server.base_url}/ui", timeout=30).status_code == 200
        trackers = resource_trackers_in(session=server.process.pid)
        assert trackers  # the write process's spawn started one
        if how == "SIGTERM":  # the server stops it, and ends as a terminated process does
            assert server.stop() == -signal.SIGTERM
        else:
            server.kill()  # no shutdown code of the server runs: the dashboard sees it gone
        wait_for(lambda: not alive(dashboard), seconds=15)
        wait_for(lambda: not folder.exists(), seconds=10)
        if how == "SIGTERM":  # and the write process's queues and locks with it
            wait_for(lambda: not any(alive(pid) for pid in trackers), seconds=15)
            assert "leaked" not in server.log()  # what the tracker says of any left behind
