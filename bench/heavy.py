"""The heavy requests of issue 11: a snapshot of a million observations and an import of
200,000 contributions, each against a floor measured in the same run.

- snapshot: `GET /snapshot?format=npz` through a real server; the floor is the driver alone
  fetching the same rows (the part no encoding can avoid). Memory is the server's peak RSS
  above its idle RSS (the kernel's high-water mark, reset before the request).
- import: `priorstore import FILE` of a generated export; the floor is the same process
  reading and parsing the file and decoding every delta (the checks need no less).
- domain pages: the first page of `GET /v1/domains` over 10,000 domains, and the SDK
  walking all of them, beside `/healthz` on the same server.
- trajectory stall: the slowest small look-up while a 1,000,000-step trajectory is submitted
  to the same one-worker server (at most 50 ms), against the slowest one while it is idle.
"""

from __future__ import annotations

import base64
import contextlib
import json
import sqlite3
import subprocess
import tempfile
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import httpx
import numpy as np

import harness
from actionpriors.client import PriorClient
from figures import ACTIONS, Config, Row, many_key_q, repeat
from priorstore.counting.deltas import q_function_delta
from priorstore.ops import transfer
from priorstore.store.delta import Delta

SNAPSHOT_SECONDS, SNAPSHOT_MIB = 2.0, 300
IMPORT_SECONDS = 60.0
IMPORT_TEMPLATES = 1000  # distinct deltas, cycled under unique uids
STALL_MS = 50  # the longest a small read may wait behind a big write


def _status_kib(pid: int, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1])
    raise RuntimeError(f"no {field} for {pid}")


def _fetch_floor(database: str, domain: str) -> float:
    started = time.perf_counter()
    with sqlite3.connect(database) as conn:
        cursor = conn.execute(
            "SELECT obs_key, action, count FROM counts WHERE domain_id = "
            "(SELECT id FROM domains WHERE name = ?) ORDER BY obs_key",
            (domain,),
        )
        while cursor.fetchmany(65_536):
            pass
    return time.perf_counter() - started


def snapshot(config: Config) -> list[Row]:
    observations, q = many_key_q(config.rows)
    with (
        harness.sqlite_store() as db,
        # The snapshot cache off: each timed fetch reads and encodes, as a new version's first does.
        harness.priorstore(db, ACCESS_LOG="false", SNAPSHOT_CACHE_BYTES="0") as (url, pid),
        PriorClient(base_url=url, timeout=600) as client,
        httpx.Client(base_url=url, timeout=600) as http,
    ):
        client.create_domain("big", ACTIONS)
        client.submit_q_function("big", q, observations)
        http.get("/v1/domains/big/snapshot", params={"format": "npz"})  # warm the page cache
        floor = repeat(config, lambda r: _fetch_floor(db.split("///", 1)[1], "big"))
        grown: list[float] = []
        body_mib: list[float] = []

        def once(r: int) -> float:
            idle = _status_kib(pid, "VmRSS")
            Path(f"/proc/{pid}/clear_refs").write_text("5")  # reset the peak RSS
            started = time.perf_counter()
            response = http.get("/v1/domains/big/snapshot", params={"format": "npz"})
            seconds = time.perf_counter() - started
            assert response.status_code == 200
            grown.append((_status_kib(pid, "VmHWM") - idle) / 1024)
            body_mib.append(len(response.content) / 2**20)
            return seconds

        seconds = repeat(config, once)
    mib = float(np.median(grown))
    n = f"{config.rows:,}"
    return [
        Row(
            f"snapshot npz, {n} observations",
            f"<= {SNAPSHOT_SECONDS:g} s",
            f"{seconds:.2f} s",
            f"floor {floor:.2f} s (driver fetch)",
            f"{seconds / floor:.1f}x floor",
            seconds <= SNAPSHOT_SECONDS,
        ),
        Row(
            f"snapshot npz, {n} observations, memory",
            f"<= {SNAPSHOT_MIB} MiB above idle",
            f"+{mib:.0f} MiB peak",
            f"body {body_mib[0]:.0f} MiB",
            "-",
            mib <= SNAPSHOT_MIB,
        ),
    ]


def _export_file(path: Path, contributions: int) -> None:
    """An export of `contributions` small Q-functions (8 rows over 64 keys each)."""
    rng = np.random.default_rng(0)
    templates = []
    for _ in range(IMPORT_TEMPLATES):
        keys = np.array(sorted({f"k{i}" for i in rng.integers(0, 64, 8)}))
        delta = q_function_delta(keys, np.arange(keys.shape[0]), rng.random((keys.shape[0], 4)), 1.0, "split")
        templates.append((base64.b64encode(delta.to_bytes()).decode(), int(keys.shape[0])))
    items = []
    for i in range(contributions):
        blob, rows = templates[i % IMPORT_TEMPLATES]
        items.append(
            {
                "uid": uuid.UUID(int=i).hex,
                "kind": "q_function",
                "label": "",
                "weight": 1.0,
                "n_rows": rows,
                "created_at": "2026-12-01T00:00:00Z",
                "retracted_at": None,
                "delta": blob,
                "version": i + 1,  # as an export records it: a copy keeps its versions
            }
        )
    document = {
        "format": transfer.EXPORT_FORMAT,
        "domain": {"name": "imported", "actions": ACTIONS},
        "contributions": items,
    }
    path.write_text(json.dumps(document))


def _parse_floor(path: Path) -> float:
    started = time.perf_counter()
    document = transfer.parse_document(path.read_bytes())
    for item in document.contributions:
        Delta.from_bytes(base64.b64decode(item.delta))
    return time.perf_counter() - started


def big_import(config: Config) -> list[Row]:
    contributions = 20_000 if config.quick else 200_000
    with tempfile.TemporaryDirectory(prefix="priorstore-bench-") as folder:
        export = Path(folder) / "export.json"
        _export_file(export, contributions)
        floor = repeat(config, lambda r: _parse_floor(export))

        peaks: list[float] = []

        def once(r: int) -> float:
            url = f"sqlite:///{folder}/target-{r}.sqlite"
            command = [str(harness.BIN / "priorstore"), "import", str(export), "--database-url", url]
            started = time.perf_counter()
            process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            peak = 0
            while process.poll() is None:  # the child's own high-water mark, since its exec
                with contextlib.suppress(OSError, RuntimeError):
                    peak = max(peak, _status_kib(process.pid, "VmHWM"))
                time.sleep(0.05)
            seconds = time.perf_counter() - started
            assert process.returncode == 0
            peaks.append(peak / 1024)
            return seconds

        seconds = repeat(config, once)
        peak_mib = max(peaks)
        size_mib = export.stat().st_size / 2**20
    return [
        Row(
            f"import {contributions:,} contributions (CLI, SQLite)",
            f"<= {IMPORT_SECONDS:g} s",
            f"{seconds:.1f} s",
            f"floor {floor:.1f} s (parse + decode)",
            f"{seconds / floor:.1f}x floor",
            seconds <= IMPORT_SECONDS,
        ),
        Row(
            f"import {contributions:,} contributions, memory",
            "bounded",
            f"{peak_mib:.0f} MiB peak RSS",
            f"export file {size_mib:.0f} MiB",
            f"{peak_mib / size_mib:.1f}x file",
            None,
        ),
    ]


def _worst_read(url: str, seconds: float | None, during: Callable[[], object] | None = None) -> float:
    """The slowest small look-up, reading every 10 ms for `seconds` or while `during` runs."""
    worst, done = 0.0, threading.Event()

    def reads() -> None:
        nonlocal worst
        with httpx.Client(base_url=url, timeout=300) as http:
            while not done.is_set():
                started = time.perf_counter()
                http.get("/v1/domains/t/priors", params={"obs": "k1"})
                worst = max(worst, time.perf_counter() - started)
                time.sleep(0.01)

    reader = threading.Thread(target=reads)
    reader.start()
    if during is None:
        time.sleep(seconds or 0)
    else:
        time.sleep(0.3)
        during()
        time.sleep(0.3)
    done.set()
    reader.join()
    return worst


def trajectory_stall(config: Config) -> list[Row]:
    """The slowest small read while one 1,000,000-step trajectory is submitted, 1 worker."""
    steps = config.rows
    trajectory = [{"obs": f"k{i % 5000}", "action": i % 4} for i in range(steps)]
    body = json.dumps({"trajectories": [trajectory]}).encode()
    with (
        harness.sqlite_store() as db,
        harness.priorstore(db, ACCESS_LOG="false") as (url, _),
        httpx.Client(base_url=url, timeout=600) as http,
    ):
        http.post("/v1/domains", json={"name": "t", "actions": ACTIONS})

        def submit() -> None:
            answer = http.post(
                "/v1/domains/t/trajectories", content=body, headers={"Content-Type": "application/json"}
            )
            assert answer.status_code == 201

        idle = repeat(config, lambda r: _worst_read(url, 3.0))
        busy = repeat(config, lambda r: _worst_read(url, None, submit))
    return [
        Row(
            f"slowest small read during a {steps:,}-step trajectory, 1 worker",
            f"<= {STALL_MS} ms",
            f"{busy * 1000:.0f} ms",
            f"idle {idle * 1000:.0f} ms",
            f"{busy / idle:.1f}x idle",
            busy * 1000 <= STALL_MS,
        )
    ]


def domain_pages(config: Config) -> list[Row]:
    """`GET /v1/domains` with 10,000 domains: the first page, and every page walked by the SDK."""
    n = 1_000 if config.quick else 10_000
    with harness.sqlite_store() as db:
        subprocess.run([str(harness.BIN / "priorstore"), "migrate", "--database-url", db], check=True)
        with sqlite3.connect(db.split("///", 1)[1]) as conn:
            conn.executemany(
                "INSERT INTO domains (name, actions, pseudocount, tie_policy, description, version, "
                "created_at) "
                "VALUES (?, '[\"a\", \"b\"]', '[1.0, 1.0]', 'split', '', 0, ?)",
                [(f"d{i:05d}", "2026-12-01 00:00:00") for i in range(n)],
            )
        with (
            harness.priorstore(db, ACCESS_LOG="false") as (url, _),
            httpx.Client(base_url=url, timeout=600) as http,
            PriorClient(base_url=url, timeout=600) as client,
        ):
            health = repeat(config, lambda r: _timed(lambda: http.get("/healthz")))
            first = repeat(config, lambda r: _timed(lambda: http.get("/v1/domains")))
            walk = repeat(config, lambda r: _timed(lambda: client.list_domains()))
            assert len(client.list_domains()) == n
    return [
        Row(
            f"GET /v1/domains, first page of {n:,} domains",
            "informational",
            f"{first * 1000:.1f} ms",
            f"/healthz {health * 1000:.1f} ms",
            f"{first / health:.0f}x /healthz",
            None,
        ),
        Row(f"list_domains() walking all {n:,} domains", "informational", f"{walk:.2f} s", "-", "-", None),
    ]


def _timed(call: Callable[[], object]) -> float:
    started = time.perf_counter()
    call()
    return time.perf_counter() - started


FIGURES = {
    "snapshot-npz": snapshot,
    "import-200k": big_import,
    "trajectory-stall": trajectory_stall,
    "domain-pages": domain_pages,
}
