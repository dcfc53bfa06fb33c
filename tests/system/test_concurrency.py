"""Many writer processes at once through two uvicorn workers: no increment lost, none doubled.

Four writer processes send fifty submissions each (Q-functions, and every fifth a trajectory
set), all starting at the same instant, to `priorstore serve --workers 2`. Afterwards the
counts must be exact, the domain's version must equal the number of contributions, verify must
pass, and no client may have seen a 5xx or "database is locked". The same runs on SQLite and on
PostgreSQL. Concurrent duplicates of one Idempotency-Key must apply once.
"""

import json
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import httpx
import numpy as np

from ..support import all_contributions, serving, verify_cli

DOMAIN = "maze"
N_WRITERS = 4
PER_WRITER = 50

# One writer process: waits for the common start time, sends its submissions, prints a report.
WRITER = r"""
import json, sys, time
from collections import Counter
import httpx

base_url, writer, n, start_at = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
statuses, problems = Counter(), []
time.sleep(max(0.0, start_at - time.time()))
with httpx.Client(base_url=base_url, timeout=120) as http:
    for i in range(n):
        key = f"w{writer}-{i}"
        if i % 5 == 4:
            path = "/v1/domains/maze/trajectories"
            steps = [{"obs": "shared", "action": i % 4}, {"obs": f"t{i % 3}", "action": None}]
            body = {"trajectories": [steps]}
        else:
            path = "/v1/domains/maze/q-functions"
            rows = [(f"s{i % 10}", (writer + i) % 4), ("shared", i % 4), (f"w{writer}", writer % 4)]
            q = [[float(a == best) for a in range(4)] for _, best in rows]
            body = {"observations": [o for o, _ in rows], "q": q}
        response = http.post(path, json=body, headers={"Idempotency-Key": key})
        statuses[response.status_code] += 1
        if response.status_code != 201 or "locked" in response.text:
            problems.append(f"{key}: {response.status_code} {response.text[:200]}")
print(json.dumps({"statuses": statuses, "problems": problems}))
"""


def expected_counts() -> dict[str, np.ndarray]:
    """What the writers' submissions add up to, computed here independently of the server."""
    total: dict[str, np.ndarray] = {}

    def add(obs: str, action: int) -> None:
        total.setdefault(obs, np.zeros(4))[action] += 1.0

    for writer in range(N_WRITERS):
        for i in range(PER_WRITER):
            if i % 5 == 4:
                add("shared", i % 4)  # the last step has no action and counts nothing
            else:
                add(f"s{i % 10}", (writer + i) % 4)
                add("shared", i % 4)
                add(f"w{writer}", writer % 4)
    return total


def run_writers(base_url: str) -> list[dict]:
    start_at = f"{time.time() + 2.0}"  # every process imported and waiting: they start together
    processes = [
        subprocess.Popen(
            [sys.executable, "-c", WRITER, base_url, str(w), str(PER_WRITER), start_at],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for w in range(N_WRITERS)
    ]
    reports = []
    for process in processes:
        out, err = process.communicate(timeout=300)
        assert process.returncode == 0, err
        reports.append(json.loads(out))
    return reports


def test_writer_processes_through_two_workers_lose_no_increment(database_url: str, tmp_path: Path) -> None:
    with serving(database_url, tmp_path / "server.log", "--workers", "2") as server:
        with httpx.Client(base_url=server.base_url, timeout=60) as http:
            created = http.post(
                "/v1/domains", json={"name": DOMAIN, "actions": list("NSEW"), "pseudocount": 1.0}
            )
            assert created.status_code == 201

        started = time.monotonic()
        reports = run_writers(server.base_url)
        elapsed = time.monotonic() - started

        assert [r["problems"] for r in reports] == [[]] * N_WRITERS
        assert sum(r["statuses"].get("201", 0) for r in reports) == N_WRITERS * PER_WRITER
        with httpx.Client(base_url=server.base_url, timeout=60) as http:
            domain = http.get(f"/v1/domains/{DOMAIN}").json()
            ledger = all_contributions(http, DOMAIN)
            snapshot = http.get(f"/v1/domains/{DOMAIN}/snapshot").json()
        log = server.log()
    assert "database is locked" not in log
    assert domain["version"] == domain["n_contributions"] == len(ledger) == N_WRITERS * PER_WRITER
    assert sorted(c["version"] for c in ledger) == list(range(1, N_WRITERS * PER_WRITER + 1))
    expected = expected_counts()
    assert sorted(snapshot["observations"]) == sorted(expected)
    for key, alpha in zip(snapshot["observations"], snapshot["alpha"], strict=True):
        np.testing.assert_array_equal(np.asarray(alpha) - 1.0, expected[key])
    checked = verify_cli(database_url)
    assert checked.returncode == 0, checked.stdout
    assert elapsed < 120


def test_concurrent_duplicates_of_one_idempotency_key_apply_once(database_url: str, tmp_path: Path) -> None:
    body = {"observations": ["a", "b"], "q": [[1, 0, 0, 0], [0, 1, 0, 0]], "label": "dup"}
    with serving(database_url, tmp_path / "server.log", "--workers", "2") as server:
        with httpx.Client(base_url=server.base_url) as http:
            assert (
                http.post(
                    "/v1/domains", json={"name": DOMAIN, "actions": list("NSEW"), "pseudocount": 1.0}
                ).status_code
                == 201
            )
        barrier = threading.Barrier(8)
        answers: list[httpx.Response] = []
        lock = threading.Lock()

        def send() -> None:
            with httpx.Client(base_url=server.base_url, timeout=60) as http:
                barrier.wait()
                response = http.post(
                    f"/v1/domains/{DOMAIN}/q-functions", json=body, headers={"Idempotency-Key": "once"}
                )
            with lock:
                answers.append(response)

        threads = [threading.Thread(target=send) for _ in range(8)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(timeout=60)
        with httpx.Client(base_url=server.base_url) as http:
            domain = http.get(f"/v1/domains/{DOMAIN}").json()
            snapshot = http.get(f"/v1/domains/{DOMAIN}/snapshot").json()
    statuses = Counter(a.status_code for a in answers)
    assert set(statuses) <= {201, 409} and statuses[201] >= 1, statuses
    first = [a for a in answers if a.status_code == 201 and a.headers["Idempotent-Replayed"] == "false"]
    assert len(first) == 1  # exactly one request applied it; the others were told it was a replay
    # and every replay, the one that lost the race on the key's constraint too, is its answer byte for byte
    assert {a.content for a in answers if a.status_code == 201} == {first[0].content}
    assert domain["version"] == 1 and domain["n_contributions"] == 1
    assert snapshot["alpha"] == [[2, 1, 1, 1], [1, 2, 1, 1]]
