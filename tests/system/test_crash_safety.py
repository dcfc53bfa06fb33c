"""kill -9 in the middle of a stream of submissions: nothing acknowledged is lost, nothing is
counted twice, nothing is half applied.

A writer streams Q-functions (each with its own Idempotency-Key and label) to a real server;
the server's process group is killed with SIGKILL at a random moment, then restarted. Every
acknowledged contribution must be in the ledger exactly once; the one in flight may be there
or not, and retrying it with its key applies it at most once; the counts must equal what the
ledger's contributions add up to, and `priorstore verify` must pass. Several rounds run on one
SQLite file, one on PostgreSQL.
"""

import random
import threading
import time
import zlib
from collections import Counter
from pathlib import Path

import httpx
import numpy as np

from ..support import Server, all_contributions, verify_cli

DOMAIN = "maze"
N_ACTIONS = 4
ROWS = 2000  # big enough that a kill often lands inside a transaction
N_KEYS = 300


def body_for(label: str) -> dict:
    """The submission a label stands for, reproducible from the label alone."""
    rng = np.random.default_rng(zlib.crc32(label.encode()))
    obs = rng.integers(0, N_KEYS, size=ROWS)
    q = rng.permuted(np.tile(np.arange(N_ACTIONS), (ROWS, 1)), axis=1)  # no ties: one argmax per row
    return {"observations": [f"k{n}" for n in obs], "q": q.tolist(), "label": label}


def counts_for(labels: list[str]) -> dict[str, np.ndarray]:
    total: dict[str, np.ndarray] = {}
    for label in labels:
        body = body_for(label)
        best = np.argmax(np.asarray(body["q"]), axis=1)
        for key, action in zip(body["observations"], best, strict=True):
            total.setdefault(key, np.zeros(N_ACTIONS))[action] += 1.0
    return total


def submit(http: httpx.Client, label: str) -> httpx.Response:
    return http.post(
        f"/v1/domains/{DOMAIN}/q-functions", json=body_for(label), headers={"Idempotency-Key": label}
    )


class Writer(threading.Thread):
    """Streams submissions until the server goes away; remembers what was acknowledged."""

    def __init__(self, base_url: str, round_no: int) -> None:
        super().__init__(daemon=True)
        self.base_url = base_url
        self.round_no = round_no
        self.acknowledged: list[str] = []
        self.in_flight: list[str] = []  # sent, but no answer came back
        self.refused: list[str] = []  # answers other than 201: there must be none

    def run(self) -> None:
        with httpx.Client(base_url=self.base_url, timeout=30) as http:
            for i in range(10_000):
                label = f"r{self.round_no}-{i}"
                try:
                    response = submit(http, label)
                except httpx.TransportError:
                    self.in_flight.append(label)
                    return
                if response.status_code != 201:
                    self.refused.append(f"{label}: {response.status_code} {response.text}")
                    return
                self.acknowledged.append(label)


def test_kill_minus_9_mid_stream_loses_nothing_acknowledged_and_counts_nothing_twice(
    database_url: str, tmp_path: Path
) -> None:
    rounds = 4 if database_url.startswith("sqlite") else 1
    rng = random.Random(20240611)
    log = tmp_path / "server.log"
    server = Server(database_url, log)
    with httpx.Client(base_url=server.base_url) as http:
        assert (
            http.post(
                "/v1/domains", json={"name": DOMAIN, "actions": list("NSEW"), "pseudocount": 1.0}
            ).status_code
            == 201
        )
    attempted: list[str] = []
    for round_no in range(rounds):
        writer = Writer(server.base_url, round_no)
        writer.start()
        while len(writer.acknowledged) < 3:  # let the stream get going, then kill at a random moment
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.5))
        server.kill()
        writer.join(timeout=60)
        assert not writer.is_alive()
        assert writer.refused == []
        assert writer.in_flight, "the writer should have had a request in flight when the server died"

        server = Server(database_url, log)
        with httpx.Client(base_url=server.base_url, timeout=30) as http:
            labels = Counter(c["label"] for c in all_contributions(http, DOMAIN))
            for label in attempted + writer.acknowledged:
                assert labels[label] == 1, f"{label} was acknowledged, found {labels[label]} times"
            for label in writer.in_flight:
                assert labels[label] in (0, 1)
                retry = submit(http, label)
                assert retry.status_code == 201
                assert retry.headers["Idempotent-Replayed"] == ("true" if labels[label] else "false")
            attempted += writer.acknowledged + writer.in_flight

            ledger = all_contributions(http, DOMAIN)
            assert sorted(c["label"] for c in ledger) == sorted(attempted)  # each exactly once
            domain = http.get(f"/v1/domains/{DOMAIN}").json()
            assert domain["version"] == len(attempted)
            snapshot = http.get(f"/v1/domains/{DOMAIN}/snapshot").json()
        expected = counts_for(attempted)
        assert sorted(snapshot["observations"]) == sorted(expected)
        stored = dict(zip(snapshot["observations"], np.asarray(snapshot["alpha"]) - 1.0, strict=True))
        for key, counts in expected.items():
            np.testing.assert_allclose(stored[key], counts)
        checked = verify_cli(database_url)
        assert checked.returncode == 0, checked.stdout + checked.stderr
    server.stop()
    assert "database is locked" not in server.log()
