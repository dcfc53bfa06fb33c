"""A `priorstore serve` process the reliability tests can kill -9, SIGTERM, and read the log of.

Unlike `servers.running_server`, the process leads its own process group (so a kill reaches
every uvicorn worker), and its output goes to a file rather than an unread pipe, which a busy
server would fill and then block on.
"""

import os
import signal
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

import httpx

from .servers import PRIORSTORE, free_port, wait_until_ready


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
