"""`priorstore serve` in a terminal prints a short line per failed request and nothing per
success (LOG_LEVEL=debug shows those too); LOG_FORMAT=json, or any output that is not a
terminal, keeps one JSON line per request for log collectors."""

import json
import os
import pty
import subprocess
from pathlib import Path

import httpx
import pytest

from ..support import PRIORSTORE, free_port, wait_until_ready


def served_in_a_terminal(tmp_path: Path, env: dict[str, str]) -> list[str]:
    """The lines a terminal shows after a 200 and a 404 (the start-up block and uvicorn's left out)."""
    port = free_port()
    controller, terminal = pty.openpty()
    process = subprocess.Popen(
        [
            str(PRIORSTORE),
            "serve",
            "--port",
            str(port),
            "--database-url",
            f"sqlite:///{tmp_path / 's.sqlite'}",
        ],
        stdin=subprocess.DEVNULL,
        stdout=terminal,
        stderr=terminal,
        env={**os.environ, **env},
    )
    os.close(terminal)
    try:
        wait_until_ready(f"http://127.0.0.1:{port}/readyz", process, timeout=30)
        assert httpx.get(f"http://127.0.0.1:{port}/v1/domains").status_code == 200
        assert httpx.get(f"http://127.0.0.1:{port}/v1/domains/nowhere").status_code == 404
    finally:
        process.terminate()
        process.wait(timeout=30)
    output = b""
    while True:
        try:
            chunk = os.read(controller, 65536)
        except OSError:  # the terminal's other side is closed: all of it was read
            break
        if not chunk:
            break
        output += chunk
    os.close(controller)
    lines = output.decode(errors="replace").splitlines()
    return [line for line in lines if "/v1/" in line or "/readyz" in line]


def test_a_terminal_shows_one_short_line_per_failure_and_none_per_success(tmp_path: Path) -> None:
    lines = served_in_a_terminal(tmp_path, {})
    assert len(lines) == 1, lines
    stamp, status, method, path, duration, unit = lines[0].split()
    assert (status, method, path, unit) == ("404", "GET", "/v1/domains/nowhere", "ms")
    assert len(stamp) == 8 and float(duration) >= 0


def test_log_level_debug_shows_successes_too(tmp_path: Path) -> None:
    lines = served_in_a_terminal(tmp_path, {"LOG_LEVEL": "debug"})
    statuses = [line.split()[1] for line in lines if "/v1/domains" in line]
    assert statuses == ["200", "404"]


@pytest.mark.parametrize("env", [{"LOG_FORMAT": "json"}, {"LOG_FORMAT": "JSON", "LOG_LEVEL": "debug"}])
def test_log_format_json_keeps_one_json_line_per_request_on_a_terminal(
    tmp_path: Path, env: dict[str, str]
) -> None:
    lines = [line for line in served_in_a_terminal(tmp_path, env) if "/v1/domains" in line]
    assert [json.loads(line)["status"] for line in lines] == [200, 404]
