"""Memory follows the keys' real size: one long observation key among many short ones costs
about what the short ones cost alone, on submission and on every later read.

Fixed-width numpy strings gave every key the longest key's width, so one 512-character key
among 60,000 short ones multiplied each key array by about forty. The server's peak resident
memory (VmHWM, from /proc) is measured around the same traffic twice: first with short keys
only (the control), then with the long key added; the second may not need much more.
"""

from pathlib import Path

import httpx
import numpy as np

from ..support import serving

N_KEYS = 60_000
LONG_KEY = "L" * 512
SLACK_KIB = 48 * 1024  # without the fix the long key's traffic peaked hundreds of MiB higher


def peak_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    raise AssertionError(f"no VmHWM for {pid}")


def _traffic(http: httpx.Client, domain: str, keys: list[str]) -> None:
    """Submit the keys twice (two versions), then read as of the first, filtered and live."""
    assert http.post("/v1/domains", json={"name": domain, "actions": ["a", "b"]}).status_code == 201
    q = np.zeros((len(keys), 2))
    q[:, 0] = 1.0
    ids = []
    for _ in range(2):
        body = {"observations": keys, "q": q.tolist()}
        submitted = http.post(f"/v1/domains/{domain}/q-functions", json=body)
        assert submitted.status_code == 201
        ids.append(submitted.json()["id"])
    for params in ({"as_of": 1}, {"exclude": ids[1]}, {}):
        snapshot = http.get(f"/v1/domains/{domain}/snapshot", params=params)
        assert snapshot.status_code == 200
        assert len(snapshot.json()["observations"]) == len(keys)
    known = http.get(f"/v1/domains/{domain}/priors", params={"obs": keys[-1], "as_of": 1}).json()["known"]
    assert known == [True]


def test_one_long_key_among_many_short_ones_costs_about_what_they_do(tmp_path: Path) -> None:
    short = [f"s{i:07d}" for i in range(N_KEYS)]
    with (
        serving(f"sqlite:///{tmp_path / 'store.sqlite'}", tmp_path / "server.log") as server,
        httpx.Client(base_url=server.base_url, timeout=300) as http,
    ):
        _traffic(http, "warm-up", short[:1000])
        before = peak_kib(server.process.pid)
        _traffic(http, "control", short)
        control = peak_kib(server.process.pid)
        _traffic(http, "long", [*short, LONG_KEY])
        long_key = peak_kib(server.process.pid)
    assert long_key - control <= max(SLACK_KIB, control - before), (before, control, long_key)
