"""What a server costs while a load runs, read from /proc: the service's CPU and RSS (its
process and the uvicorn workers under it) and, on PostgreSQL, the CPU of the database's own
backends, which do the counting there."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import create_engine, text

import harness

PAGE = os.sysconf("SC_PAGE_SIZE")
TICK = os.sysconf("SC_CLK_TCK")


def _stat(pid: int) -> list[str] | None:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def service_pids(pid: int) -> list[int]:
    """The server process and its direct children (uvicorn's workers)."""
    pids = [pid]
    for stat in Path("/proc").glob("[0-9]*/stat"):
        fields = _stat(int(stat.parent.name))
        if fields is not None and int(fields[1]) == pid:
            pids.append(int(stat.parent.name))
    return pids


def rss_bytes(pid: int) -> int:
    """Resident memory of the server and its workers (pages counted once per process)."""
    total = 0
    for each in service_pids(pid):
        fields = _stat(each)
        if fields is not None:
            total += int(fields[21]) * PAGE
    return total


def process_cpu(pids: list[int]) -> dict[int, float]:
    """User + system CPU seconds of each process still alive."""
    usage = {}
    for pid in pids:
        fields = _stat(pid)
        if fields is not None:
            usage[pid] = (int(fields[11]) + int(fields[12])) / TICK
    return usage


class PostgresBackends:
    """The CPU of the backends connected to one database, which a load's requests make work."""

    def __init__(self, database_url: str) -> None:
        self.database = database_url.rsplit("/", 1)[1]
        self._engine = create_engine(harness.PG_ADMIN_URL)

    def pids(self) -> list[int]:
        query = text("SELECT pid FROM pg_stat_activity WHERE datname = :name AND pid <> pg_backend_pid()")
        with self._engine.connect() as conn:
            return [int(pid) for (pid,) in conn.execute(query, {"name": self.database})]

    def cpu(self) -> dict[int, float]:
        return process_cpu(self.pids())

    def close(self) -> None:
        self._engine.dispose()


@dataclass(frozen=True)
class Usage:
    service_cpu_s: float
    database_cpu_s: float  # PostgreSQL's backends of this database (0 on SQLite: it is in-process)
    peak_rss_bytes: int


class UsageWindow:
    """CPU between `start()` and `stop()`, and the largest RSS seen by `sample()` in between."""

    def __init__(self, pid: int, backends: PostgresBackends | None) -> None:
        self.pid, self.backends = pid, backends
        self.peak_rss = 0

    def start(self) -> None:
        self._service = harness.cpu_seconds(self.pid)
        self._database = self.backends.cpu() if self.backends else {}
        self.sample()

    def sample(self) -> None:
        self.peak_rss = max(self.peak_rss, rss_bytes(self.pid))

    def stop(self) -> Usage:
        self.sample()
        service = harness.cpu_seconds(self.pid) - self._service
        database = 0.0
        if self.backends is not None:
            # A backend that connected during the window counts from zero.
            now = self.backends.cpu()
            database = sum(cpu - self._database.get(pid, 0.0) for pid, cpu in now.items())
        return Usage(service, database, self.peak_rss)
