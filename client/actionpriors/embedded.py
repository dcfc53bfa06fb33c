"""An embedded prior store: the real service on a throw-away SQLite file, for one run.

Experiments must get their priors through the store, as any remote learner would. When no
store URL is given they start one here: ``priorstore serve`` in a child process on a free
loopback port, so the learner and the server do not share a GIL and the HTTP path is the
one users run. ``server_process`` is the general runner the tests and benchmarks use too.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

import httpx

from actionpriors.extras import require_server

#: `python -m` rather than the `priorstore` script, so any interpreter with the package works.
_SERVE = [sys.executable, "-m", "priorstore", "serve"]


def free_port() -> int:
    """A loopback port that was free a moment ago (the OS picks it)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@contextmanager
def server_process(
    command: list[str],
    ready_url: str,
    *,
    env: dict[str, str] | None = None,
    cwd: Path | None = None,
    log: Path | None = None,
    startup_timeout: float = 60.0,
) -> Iterator[subprocess.Popen[bytes]]:
    """Run a server until ``ready_url`` answers 200, yield it, then stop it with SIGTERM.

    Its output goes to ``log`` (or a temporary file), never to a pipe nobody reads: a busy
    server would fill the pipe and block. The output's tail explains a failed start.
    """
    full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
    with log.open("wb") if log is not None else tempfile.TemporaryFile() as output:
        process = subprocess.Popen(command, env=full_env, cwd=cwd, stdout=output, stderr=subprocess.STDOUT)
        try:
            wait_until_ready(ready_url, process, startup_timeout, output)
            yield process
        finally:
            _stop(process)


@contextmanager
def embedded_store(
    directory: Path | None = None, *, port: int | None = None, startup_timeout: float = 60.0
) -> Iterator[str]:
    """Serve a fresh store and yield its base URL; stop it (SIGTERM) on exit.

    The SQLite file lives in ``directory`` when given (it is kept), else in a temporary
    directory removed afterwards. The server's log goes to ``server.log`` beside it. Needs
    the server extra (`MissingServerExtraError` names it otherwise).
    """
    require_server("the embedded store")
    with tempfile.TemporaryDirectory(prefix="priorstore-") as tmp:
        where = Path(directory) if directory is not None else Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        port = port or free_port()
        database_url = f"sqlite:///{where / 'store.sqlite'}"
        command = [*_SERVE, "--port", str(port), "--database-url", database_url]
        base_url = f"http://127.0.0.1:{port}"
        with server_process(
            command,
            f"{base_url}/readyz",
            env={"ACCESS_LOG": "false"},
            log=where / "server.log",
            startup_timeout=startup_timeout,
        ):
            yield base_url


def wait_until_ready(
    url: str, process: subprocess.Popen[bytes], timeout: float = 60.0, output: IO[bytes] | None = None
) -> None:
    """Poll ``url`` until it answers 200; fail early, with the output's tail, if the server exits."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"the server at {url} exited with {process.returncode}:\n{_tail(output)}")
        try:
            if httpx.get(url, timeout=1.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.05)
    raise TimeoutError(f"{url} was not ready after {timeout:.0f} s:\n{_tail(output)}")


def _tail(output: IO[bytes] | None, size: int = 2000) -> str:
    """The end of the server's output, read without moving the offset the server writes at."""
    if output is None:
        return ""
    end = os.fstat(output.fileno()).st_size
    return os.pread(output.fileno(), size, max(0, end - size)).decode(errors="replace")


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is not None:
        return
    process.send_signal(signal.SIGTERM)
    try:
        process.wait(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
