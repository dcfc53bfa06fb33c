"""Servers as users run them: `priorstore serve` (SQLite file or a fresh PostgreSQL database)
and the trivial FastAPI app under the same uvicorn settings, each in its own process."""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from sqlalchemy import create_engine

from actionpriors.embedded import free_port, server_process

BIN = Path(sys.executable).parent
BENCH = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH.parent))  # the repository, for the tests' support module
from tests.support import export_document as export_document  # noqa: E402 (re-exported for the benches)
from tests.support import scratch_postgres_database  # noqa: E402

PG_ADMIN_URL = os.environ.get(
    "PRIORSTORE_BENCH_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
)


def tagged_export(domain_name: str, n_contributions: int, keys_each: int, seed: int = 0) -> bytes:
    """An export document of one domain: contribution i holds observations o{i}-{j}, tagged task=i."""
    rng = np.random.default_rng(seed)
    domain = {"name": domain_name, "actions": ["N", "S", "E", "W"], "pseudocount": 1.0, "tie_policy": "split"}
    q_functions = (
        (
            sorted(f"o{i:05d}-{j:03d}" for j in range(keys_each)),
            rng.normal(size=(keys_each, 4)),
            {"task": str(i)},
        )
        for i in range(n_contributions)
    )
    return export_document(domain, q_functions)


@contextmanager
def _process(command: list[str], port: int, env: dict[str, str]) -> Iterator[tuple[str, int]]:
    """Run a server until /healthz answers; yield its URL and pid; stop it with SIGTERM."""
    base_url = f"http://127.0.0.1:{port}"
    with server_process(command, f"{base_url}/healthz", env=env) as process:
        yield base_url, process.pid


@contextmanager
def priorstore(database_url: str, *args: str, **env: str) -> Iterator[tuple[str, int]]:
    """`priorstore serve` on a free port; `env` adds settings (e.g. ACCESS_LOG=false)."""
    port = free_port()
    command = [str(BIN / "priorstore"), "serve", "--port", str(port), "--database-url", database_url, *args]
    with _process(command, port, env) as served:
        yield served


@contextmanager
def trivial_server() -> Iterator[tuple[str, int]]:
    """The HTTP floor: bench/trivial_app.py under uvicorn with the settings `serve` uses."""
    port = free_port()
    command = [str(BIN / "python"), str(BENCH / "trivial_app.py"), str(port)]
    with _process(command, port, {}) as served:
        yield served


@contextmanager
def sqlite_store() -> Iterator[str]:
    with tempfile.TemporaryDirectory(prefix="priorstore-bench-") as folder:
        yield f"sqlite:///{folder}/store.sqlite"


@contextmanager
def postgres_store() -> Iterator[str]:
    """A fresh PostgreSQL database (unmigrated: `serve` migrates it), dropped afterwards."""
    with scratch_postgres_database(PG_ADMIN_URL, "priorstore_bench", migrated=False) as url:
        yield url


def postgres_available() -> bool:
    try:
        engine = create_engine(PG_ADMIN_URL, connect_args={"connect_timeout": 3})
        with engine.connect():
            pass
        engine.dispose()
        return True
    except Exception:
        return False


def cpu_seconds(pid: int) -> float:
    """User + system CPU of a process and its children (uvicorn workers), from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(stat.parent.name) == pid or int(fields[1]) == pid:
            total += (int(fields[11]) + int(fields[12])) / tick
    return total
