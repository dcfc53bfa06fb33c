"""Past reads in their own lane: a burst of them never freezes the rest of the store.

A real `priorstore serve` with keys on holds a ledger of a few thousand contributions in one
tenant's domain. Thirty past reads (as_of, some filtered) arrive at once with that tenant's
key, while a probe keeps asking `/healthz` and another tenant's plain prior with its own
key. Every probe must answer quickly, and every past read either answers right or is
refused with the documented 503 (`unavailable`, with `Retry-After`), and answers right when
retried after it, as the SDK retries; nothing else fails.
"""

import statistics
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from ..support import PRIORSTORE, Server, export_document, serving

ACTIONS = ["N", "S", "E", "W"]
N_CONTRIBUTIONS = 3000
KEYS_EACH = 30
N_PAST_READS = 30
PROBE_BOUND_SECONDS = 0.1


def _export(n_contributions: int, keys_each: int) -> bytes:
    """An export of domain `history`: contribution i holds keys o{i}-{j}, tagged task=i%10."""
    rng = np.random.default_rng(0)
    q_functions = (
        (
            [f"o{i:05d}-{j:03d}" for j in range(keys_each)],
            rng.normal(size=(keys_each, 4)),
            {"task": str(i % 10)},
        )
        for i in range(n_contributions)
    )
    return export_document({"name": "history", "actions": ACTIONS}, q_functions)


def _key(database_url: str, *args: str) -> str:
    made = subprocess.run(
        [str(PRIORSTORE), "keys", "create", *args, "--database-url", database_url],
        capture_output=True,
        text=True,
        check=True,
    )
    return made.stdout.strip()


@pytest.fixture
def store(database_url: str, tmp_path: Path) -> Iterator[tuple[Server, str, str]]:
    """A served store with keys on: the `history` tenant's ledger, and a small `other` domain."""
    admin = _key(database_url, "--role", "admin")
    history_reader = _key(database_url, "--role", "reader", "--domain", "history")
    other_reader = _key(database_url, "--role", "reader", "--domain", "other")
    with serving(database_url, tmp_path / "server.log") as server:
        with httpx.Client(base_url=server.base_url, headers={"Authorization": f"Bearer {admin}"}) as http:
            imported = http.post("/v1/import", content=_export(N_CONTRIBUTIONS, KEYS_EACH), timeout=300)
            assert imported.is_success, imported.text
            assert http.post("/v1/domains", json={"name": "other", "actions": ACTIONS}).status_code == 201
            q = {"observations": ["here"], "q": [[0.0, 1.0, 0.0, 0.0]]}
            assert http.post("/v1/domains/other/q-functions", json=q).status_code == 201
        yield server, history_reader, other_reader


def _past_read(base_url: str, key: str, i: int, start: threading.Event, answers: list) -> None:
    # Each asks for another version, one short of a checkpoint's successor: the longest replay.
    version = 1000 + (i * 61) % 1999
    params: dict = {"as_of": version}
    if i % 3 == 1:
        params["exclude_tag"] = f"task:{i % 10}"
    path = "/v1/domains/history/snapshot" if i % 2 else "/v1/domains/history/priors"
    if path.endswith("priors"):
        params["obs"] = [f"o{version - 1:05d}-000", "never-seen"]
    with httpx.Client(base_url=base_url, headers={"Authorization": f"Bearer {key}"}, timeout=120) as http:
        start.wait()
        for _ in range(100):  # as the SDK does: a 503 is retried after its Retry-After
            response = http.get(path, params=params)
            answers.append((version, response))
            if response.status_code != 503:
                return
            time.sleep(float(response.headers["Retry-After"]))


def test_thirty_past_reads_leave_healthz_and_another_tenant_answering(
    store: tuple[Server, str, str],
) -> None:
    server, history_reader, other_reader = store
    start, done = threading.Event(), threading.Event()
    answers: list = []
    readers = [
        threading.Thread(target=_past_read, args=(server.base_url, history_reader, i, start, answers))
        for i in range(N_PAST_READS)
    ]
    probes: dict[str, list[float]] = {"healthz": [], "other tenant": []}
    probe_failures: list[str] = []

    def probe() -> None:
        headers = {"Authorization": f"Bearer {other_reader}"}
        with httpx.Client(base_url=server.base_url, headers=headers, timeout=120) as http:
            while not done.is_set():
                for name, path in (("healthz", "/healthz"), ("other tenant", "/v1/domains/other/priors")):
                    began = time.perf_counter()
                    response = http.get(path, params={"obs": "here"} if name != "healthz" else None)
                    probes[name].append(time.perf_counter() - began)
                    if response.status_code != 200:
                        probe_failures.append(f"{name}: {response.status_code} {response.text[:200]}")
                time.sleep(0.01)

    prober = threading.Thread(target=probe)
    prober.start()
    for reader in readers:
        reader.start()
    start.set()
    for reader in readers:
        reader.join(timeout=300)
    done.set()
    prober.join(timeout=60)

    assert not probe_failures
    for name, seconds in probes.items():
        assert len(seconds) >= 10, f"the probe of {name} barely ran: {seconds}"
        p99 = statistics.quantiles(seconds, n=100, method="inclusive")[98]
        assert p99 <= PROBE_BOUND_SECONDS, f"{name}: p99 {p99:.3f} s, max {max(seconds):.3f} s"
    statuses = [response.status_code for _, response in answers]
    assert set(statuses) <= {200, 503}, statuses
    assert statuses.count(200) == N_PAST_READS
    for version, response in answers:
        if response.status_code == 503:
            assert response.headers["Retry-After"].isdigit()
            assert response.json()["error"]["type"] == "unavailable"
        else:
            assert response.json()["version"] == version
