"""What the tests share: the repository's root, a PostgreSQL database of one's own,
`priorstore serve` processes (through the library's one runner, `actionpriors.embedded`),
the CLI run in process, and requests sent from many threads at once.

`running_server` is a store to talk to; `Server` is one the reliability tests can kill -9,
SIGTERM and read the log of: it leads its own process group (so a kill reaches every
uvicorn worker), and its output goes to a file rather than an unread pipe, which a busy
server would fill and then block on. The bench harness makes its databases here too.
"""

import base64
import json
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from sqlalchemy import create_engine, text
from typer.testing import CliRunner

from actionpriors.embedded import free_port, server_process, wait_until_ready
from priorstore.counting.deltas import q_function_delta
from priorstore.ops.cli import app as cli
from priorstore.store.migrate import upgrade_to_head

from .pg_ready import PG_ADMIN_URL, PG_SKIPPED

ROOT = Path(__file__).resolve().parents[1]
PRIORSTORE = Path(sys.executable).parent / "priorstore"

__all__ = [
    "PG_ADMIN_URL",
    "PRIORSTORE",
    "ROOT",
    "Server",
    "all_contributions",
    "cli_in_process",
    "contributions_in_file",
    "export_document",
    "free_port",
    "herd",
    "new_postgres_database",
    "one_line_error",
    "past_snapshots",
    "priorstore_cli",
    "rss_kib",
    "running_process",
    "running_server",
    "scratch_postgres_database",
    "serving",
    "verify_cli",
    "wait_until_ready",
]


def export_document(
    domain: Mapping[str, Any],
    q_functions: Iterable[tuple[Sequence[str], np.ndarray, dict[str, str]]],
    first: int = 0,
) -> bytes:
    """An export file as `priorstore export` writes it, of Q-functions (keys, Q rows, tags)
    with no retraction: contribution `first + i` has uid `first + i` in hex and label
    `task {first + i}`. Loading a big domain through `POST /v1/import` this way takes one
    request, where submitting it would take one per contribution."""
    created = datetime.now(UTC).replace(tzinfo=None).isoformat() + "Z"
    contributions = []
    for i, (keys, q, tags) in enumerate(q_functions, start=first):
        delta = q_function_delta(np.asarray(keys), np.arange(len(keys)), q, 1.0, "split")
        contributions.append(
            {
                "uid": f"{i:032x}",
                "kind": "q_function",
                "label": f"task {i}",
                "weight": 1.0,
                "n_rows": len(keys),
                "created_at": created,
                "retracted_at": None,
                "delta": base64.b64encode(delta.to_bytes()).decode(),
                "tags": tags,
            }
        )
    document = {"format": "priorstore-export/1", "domain": dict(domain), "contributions": contributions}
    return json.dumps(document).encode()


@contextmanager
def scratch_postgres_database(
    admin_url: str, prefix: str, migrated: bool, options: str = ""
) -> Iterator[str]:
    """A PostgreSQL database of its own on `admin_url`'s server, dropped (even with open
    connections) afterwards: the tests' and the benchmarks' one way to get one. `options`:
    the rest of its CREATE DATABASE (a collation, say)."""
    name = f"{prefix}_{uuid.uuid4().hex[:10]}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}" {options}'))
    url = admin_url.rsplit("/", 1)[0] + f"/{name}"
    try:
        if migrated:
            upgrade_to_head(url)
        yield url
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


@contextmanager
def new_postgres_database(migrated: bool = True, options: str = "") -> Iterator[str]:
    """A test's own PostgreSQL database (skipped under PRIORSTORE_TEST_PG=skip)."""
    if PG_SKIPPED:
        pytest.skip("PRIORSTORE_TEST_PG=skip: the PostgreSQL half does not run")
    with scratch_postgres_database(PG_ADMIN_URL, "priorstore_test", migrated, options) as url:
        yield url


@contextmanager
def running_process(
    command: list[str], base_url: str, env: dict[str, str] | None = None, cwd: Path | None = None
) -> Iterator[str]:
    """Run a server command until its /readyz answers, yield its URL, then stop it (SIGTERM)."""
    with server_process(command, f"{base_url}/readyz", env=env, cwd=cwd, startup_timeout=30):
        yield base_url


@contextmanager
def running_server(database_url: str, *args: str, port: int | None = None) -> Iterator[str]:
    """Start `priorstore serve` on a free port (or the one given) and yield its base URL."""
    port = port or free_port()
    command = [str(PRIORSTORE), "serve", "--port", str(port), "--database-url", database_url, *args]
    with running_process(command, f"http://127.0.0.1:{port}") as base_url:
        yield base_url


class Server:
    def __init__(self, database_url: str, log: Path, *args: str, port: int | None = None) -> None:
        self.port = port or free_port()
        self.base_url = f"http://127.0.0.1:{self.port}"
        self.log_path = log
        command = [str(PRIORSTORE), "serve", "--port", str(self.port), "--database-url", database_url, *args]
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "ACCESS_LOG": "false"}
        with open(log, "ab") as out:
            self.process = subprocess.Popen(
                command, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
            )
        try:
            wait_until_ready(f"{self.base_url}/readyz", self.process, timeout=30)
        except BaseException:
            self.kill()
            raise

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def kill(self) -> None:
        """kill -9 the whole process group: no shutdown code runs anywhere."""
        if self.process.poll() is None:
            with suppress(ProcessLookupError):  # it may have died on its own just now
                os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait(timeout=30)

    def terminate(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)

    def stop(self, timeout: float = 30) -> int:
        """SIGTERM, then wait for a clean exit (kill -9 after `timeout`)."""
        self.terminate()
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            return self.process.returncode


@contextmanager
def serving(database_url: str, log: Path, *args: str) -> Iterator[Server]:
    server = Server(database_url, log, *args)
    try:
        yield server
    finally:
        server.stop()


def all_contributions(http: httpx.Client, domain: str) -> list[dict]:
    """The whole ledger of a domain, page by page."""
    found: list[dict] = []
    after: int | None = None
    while True:
        params = {"limit": 1000} if after is None else {"limit": 1000, "after": after}
        page = http.get(f"/v1/domains/{domain}/contributions", params=params)
        assert page.status_code == 200, page.text
        body = page.json()
        found.extend(body["contributions"])
        after = body["next_after"]
        if after is None:
            return found


def priorstore_cli(
    *args: str, cwd: Path, env: Mapping[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    """`priorstore ARGS` as a user runs it in `cwd`: no DATABASE_URL or PRIORSTORE_HOME of the
    caller's, only what `env` sets."""
    clean = {k: v for k, v in os.environ.items() if k not in ("DATABASE_URL", "PRIORSTORE_HOME")}
    return subprocess.run(
        [str(PRIORSTORE), *args],
        cwd=cwd,
        env={**clean, **(env or {})},
        capture_output=True,
        text=True,
        timeout=60,
    )


def past_snapshots(http: Any, domain: str, versions: Iterable[int]) -> list[dict[str, Any]]:
    """The domain's snapshot as of each version, plain and without `task:1`, minus the ids of
    what was excluded (each store numbers its contributions its own way): what a copy made by
    export and import must answer exactly as the original does."""
    snapshots = []
    for version in versions:
        for params in ({"as_of": version}, {"as_of": version, "exclude_tag": "task:1"}):
            response = http.get(f"/v1/domains/{domain}/snapshot", params=params)
            assert response.status_code == 200, response.text
            body = response.json()
            body.pop("excluded", None)
            snapshots.append(body)
    return snapshots


def verify_cli(database_url: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(PRIORSTORE), "verify", "--database-url", database_url],
        capture_output=True,
        text=True,
        timeout=120,
    )


def rss_kib(pid: int) -> int:
    """A process's resident memory now, from /proc/<pid>/status."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError(f"no VmRSS for {pid}")


def herd(n: int, request: Callable[[int], httpx.Response]) -> list[httpx.Response]:
    """`request(i)` from n threads released together; the answers."""
    start = threading.Barrier(n)
    answers: list[httpx.Response] = []

    def run(i: int) -> None:
        start.wait()
        answers.append(request(i))

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return answers


def cli_in_process(*args: str) -> tuple[int, str]:
    """`priorstore ARGS` in this process: its exit code and what it wrote to stderr."""
    result = CliRunner().invoke(cli, list(args))
    assert "Traceback" not in result.output
    return result.exit_code, result.stderr


def one_line_error(code: int, stderr: str, expected_code: int, fragment: str) -> None:
    """The CLI failed with `expected_code` and said why in one line, `error: ...`."""
    assert code == expected_code, stderr
    assert stderr.count("\n") == 1 and stderr.startswith("error: ") and fragment in stderr, stderr


def contributions_in_file(path: Path) -> int:
    """How many ledger rows (contributions) a SQLite store file holds."""
    with sqlite3.connect(path) as conn:
        return conn.execute("SELECT count(*) FROM contributions").fetchone()[0]
