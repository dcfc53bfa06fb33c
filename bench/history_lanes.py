"""Issue 20's figures: past reads in their own lane, memory that follows the keys, filters by
set membership, and the snapshot cache's real footprint, each against a baseline of the
same run.

- A ledger of CONTRIBUTIONS contributions (100,000 in a full run, ten keys each) is imported
  into the `history` domain of a store with keys on; a second tenant, `other`, has a small
  domain of its own and a reader key scoped to it.
- A past read (as of a version just short of a checkpoint, so it replays the most a read
  can) against a plain read of the same keys; one `exclude_tag` term against 1,000.
- Thirty past reads of thirty versions at once, each retried after its 503 as the SDK does,
  while a probe asks `/healthz` and the other tenant's plain prior: their p99, the 5xx
  other than the lane's 503, and the server's peak RSS growth (VmHWM, from /proc).
- One 512-character key among LONG_KEYS short ones: the server's peak RSS growth on
  submitting them and on a past read, against the same traffic without the long key.
- DISTINCT_SNAPSHOTS distinct filtered snapshots one after another, with the 64 MiB
  snapshot cache and without it: RSS growth.
"""

from __future__ import annotations

import statistics
import subprocess
import threading
import time
from pathlib import Path

import httpx
import numpy as np

import harness
from figures import Config, Row, median, timed
from harness import tagged_export

LONG_KEY = "L" * 512
BURST = 30
DISTINCT_SNAPSHOTS = 358
SERVER_ENV = {"ACCESS_LOG": "false", "MAX_BODY_BYTES": str(1 << 30)}


def _peak_kib(pid: int) -> int:
    return _status_kib(pid, "VmHWM")


def _rss_kib(pid: int) -> int:
    return _status_kib(pid, "VmRSS")


def _status_kib(pid: int, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1])
    raise RuntimeError(f"no {field} for {pid}")


def _key(database_url: str, *args: str) -> str:
    made = subprocess.run(
        [str(harness.BIN / "priorstore"), "keys", "create", *args, "--database-url", database_url],
        capture_output=True,
        text=True,
        check=True,
    )
    return made.stdout.strip()


def _p99(seconds: list[float]) -> float:
    return statistics.quantiles(seconds, n=100, method="inclusive")[98] if len(seconds) > 1 else seconds[0]


def _burst(url: str, history_key: str, other_key: str, versions: list[int], pid: int) -> dict:
    """BURST past reads at once (retried after a 503), probed by /healthz and the other tenant."""
    start, done = threading.Event(), threading.Event()
    statuses: list[int] = []
    probes: dict[str, list[float]] = {"healthz": [], "other": []}

    def past_read(version: int) -> None:
        with httpx.Client(
            base_url=url, headers={"Authorization": f"Bearer {history_key}"}, timeout=600
        ) as http:
            start.wait()
            for _ in range(1000):
                response = http.get(
                    "/v1/domains/history/priors", params={"obs": "o00000-000", "as_of": version}
                )
                statuses.append(response.status_code)
                if response.status_code != 503:
                    return
                time.sleep(float(response.headers.get("Retry-After", "1")))

    def probe() -> None:
        with httpx.Client(
            base_url=url, headers={"Authorization": f"Bearer {other_key}"}, timeout=600
        ) as http:
            while not done.is_set():
                for name, path, params in (
                    ("healthz", "/healthz", None),
                    ("other", "/v1/domains/other/priors", {"obs": "here"}),
                ):
                    began = time.perf_counter()
                    statuses_seen = http.get(path, params=params).status_code
                    probes[name].append(time.perf_counter() - began)
                    if statuses_seen >= 500:
                        statuses.append(statuses_seen)
                time.sleep(0.01)

    before = _peak_kib(pid)
    readers = [threading.Thread(target=past_read, args=(v,)) for v in versions]
    prober = threading.Thread(target=probe)
    prober.start()
    for reader in readers:
        reader.start()
    began = time.perf_counter()
    start.set()
    for reader in readers:
        reader.join()
    elapsed = time.perf_counter() - began
    done.set()
    prober.join()
    return {
        "healthz_p99": _p99(probes["healthz"]),
        "other_p99": _p99(probes["other"]),
        "healthz_max": max(probes["healthz"]),
        "other_max": max(probes["other"]),
        "errors_5xx": sum(1 for s in statuses if s >= 500 and s != 503),
        "refused_503": statuses.count(503),
        "answered": statuses.count(200),
        "rss_growth_mib": (_peak_kib(pid) - before) / 1024,
        "seconds": elapsed,
    }


def _long_key_growth(n_keys: int, long_key: bool) -> tuple[float, float]:
    """Peak RSS growth (MiB) of a fresh server on one JSON submission, and of another fresh
    server on the same store on a past read of it (a snapshot as of that version)."""
    keys = [f"s{i:07d}" for i in range(n_keys)] + ([LONG_KEY] if long_key else [])
    q = np.zeros((len(keys), 4))
    q[:, 0] = 1.0
    body = {"observations": keys, "q": q.tolist()}
    with harness.sqlite_store() as db:
        with (
            harness.priorstore(db, **SERVER_ENV) as (url, pid),
            httpx.Client(base_url=url, timeout=600) as http,
        ):
            http.post("/v1/domains", json={"name": "keys", "actions": list("NSEW")}).raise_for_status()
            http.post("/v1/domains/keys/q-functions", json={"observations": ["warm"], "q": [[1, 0, 0, 0]]})
            http.get("/v1/domains/keys/snapshot", params={"as_of": 1}).raise_for_status()
            before = _peak_kib(pid)
            http.post("/v1/domains/keys/q-functions", json=body).raise_for_status()
            submitted = (_peak_kib(pid) - before) / 1024
            http.post("/v1/domains/keys/q-functions", json={"observations": ["later"], "q": [[1, 0, 0, 0]]})
        with (
            harness.priorstore(db, **SERVER_ENV) as (url, pid),
            httpx.Client(base_url=url, timeout=600) as http,
        ):
            http.get("/v1/domains/keys/snapshot", params={"as_of": 1}).raise_for_status()
            before = _peak_kib(pid)
            http.get("/v1/domains/keys/snapshot", params={"as_of": 2}).raise_for_status()
            read = (_peak_kib(pid) - before) / 1024
    return submitted, read


def _cache_growth(cache_bytes: int, n_contributions: int) -> float:
    """RSS growth (MiB) over DISTINCT_SNAPSHOTS distinct filtered snapshots, one at a time."""
    env = {**SERVER_ENV, "SNAPSHOT_CACHE_BYTES": str(cache_bytes), "CHECKPOINT_EVERY": "100"}
    with (
        harness.sqlite_store() as db,
        harness.priorstore(db, **env) as (url, pid),
        httpx.Client(base_url=url, timeout=600) as http,
    ):
        http.post("/v1/import", content=tagged_export("history", n_contributions, 30)).raise_for_status()
        http.get("/v1/domains/history/snapshot", params={"exclude": 1}).raise_for_status()
        before = _rss_kib(pid)
        for i in range(DISTINCT_SNAPSHOTS):
            http.get("/v1/domains/history/snapshot", params={"exclude": i + 1}).raise_for_status()
        return (_rss_kib(pid) - before) / 1024


def history_lanes(config: Config) -> list[Row]:
    n_contributions = 10_000 if config.quick else 100_000
    long_keys = 50_000 if config.quick else 200_000
    repeats = max(5, config.repeats)
    rng = np.random.default_rng(2)
    with harness.sqlite_store() as db:
        admin = _key(db, "--role", "admin")
        history_key = _key(db, "--role", "reader", "--domain", "history")
        other_key = _key(db, "--role", "reader", "--domain", "other")
        with (
            harness.priorstore(db, **SERVER_ENV) as (url, pid),
            httpx.Client(base_url=url, headers={"Authorization": f"Bearer {admin}"}, timeout=3600) as http,
        ):
            print(f"  building a {n_contributions:,}-contribution ledger ...", flush=True)
            http.post("/v1/import", content=tagged_export("history", n_contributions, 10)).raise_for_status()
            http.post("/v1/domains", json={"name": "other", "actions": ["up", "down", "left", "right"]})
            http.post("/v1/domains/other/q-functions", json={"observations": ["here"], "q": [[1, 0, 0, 0]]})
            version = n_contributions
            first = timed(
                lambda: http.get("/v1/domains/history/priors", params={"obs": "x", "as_of": version - 1})
            )
            plain = median(
                [
                    timed(lambda: http.get("/v1/domains/history/priors", params={"obs": "o00001-001"}))
                    for _ in range(20)
                ]
            )
            worst = [int(v) for v in rng.choice(range(1999, version, 1000), repeats, replace=False)]
            past = median(
                [
                    timed(
                        lambda v=v: http.get(
                            "/v1/domains/history/priors", params={"obs": "o00001-001", "as_of": v}
                        )
                    )
                    for v in worst
                ]
            )
            query = "/v1/domains/history/priors/query"
            one_term = median(
                [
                    timed(lambda: http.post(query, json={"observations": ["o1"], "exclude_tag": ["task:7"]}))
                    for _ in range(3)
                ]
            )
            terms = [f"task:{i}" for i in range(1000)]
            many_terms = median(
                [
                    timed(lambda: http.post(query, json={"observations": ["o1"], "exclude_tag": terms}))
                    for _ in range(3)
                ]
            )
            versions = [int(v) for v in rng.choice(range(1000, version), BURST, replace=False)]
            burst = _burst(url, history_key, other_key, versions, pid)
    control_submit, control_read = _long_key_growth(long_keys, long_key=False)
    long_submit, long_read = _long_key_growth(long_keys, long_key=True)
    cache_contributions = 2 * DISTINCT_SNAPSHOTS if config.quick else 2000
    cached = _cache_growth(64 * 1024 * 1024, cache_contributions)
    uncached = _cache_growth(0, cache_contributions)
    ledger = f"{n_contributions:,} contributions"
    return [
        Row(
            f"past read (worst case) vs plain read, {ledger}",
            "about a checkpoint + the versions after it",
            f"{past * 1000:.0f} ms (the first, building checkpoints: {first:.1f} s)",
            f"plain read {plain * 1000:.1f} ms",
            f"{past / plain:.0f}x",
            None,
        ),
        Row(
            "1,000 exclude_tag terms vs one",
            "about one term's cost",
            f"{many_terms * 1000:.0f} ms",
            f"one term {one_term * 1000:.0f} ms",
            f"{many_terms / one_term:.2f}x",
            many_terms <= 2 * one_term,
        ),
        Row(
            f"{BURST} concurrent past reads: /healthz p99",
            "<= 100 ms",
            f"{burst['healthz_p99'] * 1000:.0f} ms (max {burst['healthz_max'] * 1000:.0f} ms)",
            "-",
            "-",
            burst["healthz_p99"] <= 0.1,
        ),
        Row(
            f"{BURST} concurrent past reads: other tenant's plain read p99",
            "<= 100 ms",
            f"{burst['other_p99'] * 1000:.0f} ms (max {burst['other_max'] * 1000:.0f} ms)",
            f"plain read alone {plain * 1000:.1f} ms",
            "-",
            burst["other_p99"] <= 0.1,
        ),
        Row(
            f"{BURST} concurrent past reads: 5xx other than the lane's 503",
            "0",
            str(burst["errors_5xx"]),
            f"{burst['refused_503']} x 503 retried, {burst['answered']} answered in {burst['seconds']:.1f} s",
            "-",
            burst["errors_5xx"] == 0,
        ),
        Row(
            f"{BURST} concurrent past reads: peak RSS growth",
            "bounded",
            f"+{burst['rss_growth_mib']:.0f} MiB",
            "-",
            "-",
            None,
        ),
        Row(
            f"one 512-char key among {long_keys:,}: RSS on submit",
            "about the control's",
            f"+{long_submit:.0f} MiB",
            f"without it +{control_submit:.0f} MiB",
            f"{long_submit - control_submit:+.0f} MiB",
            long_submit - control_submit <= 64,
        ),
        Row(
            f"one 512-char key among {long_keys:,}: RSS on a past read",
            "about the control's",
            f"+{long_read:.0f} MiB",
            f"without it +{control_read:.0f} MiB",
            f"{long_read - control_read:+.0f} MiB",
            long_read - control_read <= 64,
        ),
        Row(
            f"{DISTINCT_SNAPSHOTS} distinct filtered snapshots, 64 MiB cache: RSS growth",
            "<= cache + work",
            f"+{cached:.0f} MiB",
            f"cache off +{uncached:.0f} MiB",
            f"{cached - uncached:+.0f} MiB",
            cached - uncached <= 64 + 16,
        ),
    ]
