"""Issue 23's figure: every dashboard page renders in at most 300 ms on a domain with 1e6
observations and 1e5 contributions.

The domain is loaded through `POST /v1/import` (1e5 requests one by one would measure
ingest, not the pages): CONTRIBUTIONS contributions of KEYS_EACH distinct state keys each,
tagged task = i % 100, then RETRACTIONS of them retracted through the API. Each page is
timed cold, as VARIANTS first views (another task left out, another version, another key:
none drawn before), of which the median and the worst are printed: one cold view on this
shared machine is as much its noise as the page. Cold, the read behind a page's figures is
moved from the live table the dashboard's process loaded in the background after the
import, as `priorstore serve` does by default, or replayed from the checkpoints it built,
given `--settle` seconds; with `--no-preload` the first view loads it in the background and
answers 202 meanwhile (both times are printed). Warm is the median of REPEATS more views of
the first variant (the summaries are kept by the read's ETag). The live pages are timed
after each of REPEATS new writes (the median and the worst). Each figure is judged against
300 ms and against the API's own `GET /v1/domains/{name}` and current snapshot measured in
the same run; last, the memory the dashboard keeps.

    .venv/bin/python bench/dashboard.py                # 1e5 x 10 = 1e6 observations
    .venv/bin/python bench/dashboard.py --contributions 10000 --keys-each 10   # a quick run
    .venv/bin/python bench/dashboard.py --no-preload --settle 30   # UI_PRELOAD=false
"""

from __future__ import annotations

import argparse
import os
import re
import sqlite3
import time
from contextlib import closing

import httpx
import numpy as np

import harness
from harness import export_document

ACTIONS = ["N", "S", "E", "W"]
DOMAIN = "big"
IMPORT_CHUNK = 20_000
RETRACTIONS = 100
REPEATS = 5
VARIANTS = 5
LIMIT_MS = 300.0


def _export(first: int, last: int, keys_each: int, rng: np.random.Generator) -> bytes:
    """Contributions first..last-1 of the domain: contribution i holds state keys
    i * keys_each .. (i + 1) * keys_each - 1, so together they cover every key once."""
    domain = {"name": DOMAIN, "actions": ACTIONS, "tie_policy": "split", "encoder": "state.v1"}
    q_functions = (
        (
            sorted(f"state.v1:{i * keys_each + j}" for j in range(keys_each)),
            rng.normal(size=(keys_each, len(ACTIONS))),
            {"task": str(i % 100)},
        )
        for i in range(first, last)
    )
    return export_document(domain, q_functions, first)


def _load(http: httpx.Client, n_contributions: int, keys_each: int) -> None:
    rng = np.random.default_rng(0)
    for first in range(0, n_contributions, IMPORT_CHUNK):
        body = _export(first, min(first + IMPORT_CHUNK, n_contributions), keys_each, rng)
        http.post("/v1/import", content=body, headers={"Content-Type": "application/json"}).raise_for_status()
    for contribution_id in rng.choice(n_contributions, RETRACTIONS, replace=False):
        http.delete(f"/v1/domains/{DOMAIN}/contributions/{int(contribution_id) + 1}").raise_for_status()


def _view(http: httpx.Client, path: str) -> tuple[float, float]:
    """A page as a browser gets it: the first answer, and the page with its figures (a big
    domain's first view answers 202 and reloads itself until its load is over; polled here
    every 50 ms rather than the page's 1 s), both in ms."""
    started = time.perf_counter()
    response = http.get(path)
    first = (time.perf_counter() - started) * 1000
    while response.status_code == 202:
        time.sleep(0.05)
        response = http.get(path)
    if response.status_code != 200:
        raise RuntimeError(f"{path}: {response.status_code} {response.text[:300]}")
    return first, (time.perf_counter() - started) * 1000


def _ms(http: httpx.Client, path: str) -> float:
    return _view(http, path)[1]


def _warm(http: httpx.Client, path: str) -> float:
    return float(np.median([_ms(http, path) for _ in range(REPEATS)]))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--contributions", type=int, default=100_000)
    parser.add_argument("--keys-each", type=int, default=10)
    parser.add_argument(
        "--settle",
        type=float,
        default=120.0,
        help="seconds to leave the keeper after the import (it builds the checkpoints past pages start from)",
    )
    parser.add_argument(
        "--no-preload",
        action="store_true",
        help="UI_PRELOAD=false: no domain is loaded before a page asks for it",
    )
    args = parser.parse_args()
    n, keys_each = args.contributions, args.keys_each
    preload = {"UI_PRELOAD": "false"} if args.no_preload else {}
    with (
        harness.sqlite_store() as db,
        harness.priorstore(db, ACCESS_LOG="false", MAX_BODY_BYTES=str(1 << 30), **preload) as (url, _),
        httpx.Client(base_url=url, timeout=3600) as http,
    ):
        started = time.perf_counter()
        _load(http, n, keys_each)
        print(
            f"loaded {n:,} contributions, {n * keys_each:,} observations "
            f"in {time.perf_counter() - started:.0f} s"
        )
        time.sleep(args.settle)  # a store that has been up a while: the keeper's work is done
        version = http.get(f"/v1/domains/{DOMAIN}").json()["version"]
        api_domain = _warm(http, f"/v1/domains/{DOMAIN}")
        api_snapshot = _warm(http, f"/v1/domains/{DOMAIN}/snapshot?format=npz")
        print(
            f"\nbaseline: GET /v1/domains/{DOMAIN} {api_domain:.0f} ms, "
            f"current npz snapshot {api_snapshot:.0f} ms"
        )
        print(
            f"{'page':32} {'cold ms':>9} {'worst':>7} {'warm ms':>9} {'cold/domain':>12} "
            f"{'cold/snapshot':>14}  <= {LIMIT_MS:.0f} ms cold, worst, warm"
        )

        def line(name: str, cold: float, worst: float, warm: float) -> None:
            verdict = " ".join("yes" if t <= LIMIT_MS else "NO" for t in (cold, worst, warm))
            print(
                f"{name:32} {cold:9.0f} {worst:7.0f} {warm:9.0f} {cold / api_domain:11.2f}x "
                f"{cold / api_snapshot:13.2f}x  {verdict}"
            )

        for name, paths in _pages(version).items():
            views = [_view(http, path) for path in paths]
            colds = [cold for _, cold in views]
            line(name, float(np.median(colds)), max(colds), _warm(http, paths[0]))
            first, cold = views[0]
            if first < cold * 0.9:
                print(f"{'':32} {first:9.0f}  first answer: 202, the page reloads until its load is over")
        # The live view of a domain being written: each view follows one new contribution.
        for name, path in {
            "domain, after each write": f"/ui/domains/{DOMAIN}",
            "store, after each write": "/ui",
        }.items():
            times = []
            for i in range(REPEATS):
                body = {
                    "observations": [f"new-{name[:5]}-{i}-{j}" for j in range(10)],
                    "q": [[1, 0, 0, 0]] * 10,
                }
                http.post(f"/v1/domains/{DOMAIN}/q-functions", json=body).raise_for_status()
                times.append(_ms(http, path))
            line(name, float(np.median(times)), max(times), float(np.median(times)))
        kept = re.search(r'data-bytes="(\d+)"', http.get("/ui").text)
        print(f"\nthe dashboard keeps {int(kept.group(1)) / 2**20:.0f} MiB of tables" if kept else "")
        _print_disk(db.removeprefix("sqlite:///"))


def _pages(version: int) -> dict[str, list[str]]:
    """Each page, as VARIANTS views none of which was drawn before (another task left out,
    another version, another key), so that each is a first view; one for the store and the
    domain, whose first view is the only one."""
    middle, quarter = version // 2, version // 4
    tasks = [7 + 10 * i for i in range(VARIANTS)]
    step = version // (3 * VARIANTS)  # versions apart: each past read decodes a checkpoint of its own
    pasts = [middle + step * (i - VARIANTS // 2) for i in range(VARIANTS)]
    keys = [f"state.v1:{123 + 200_003 * i}" for i in range(VARIANTS)]
    obs = f"/ui/domains/{DOMAIN}/observations"
    diff = f"/ui/domains/{DOMAIN}/diff"
    return {
        "store": ["/ui"],
        "domain": [f"/ui/domains/{DOMAIN}"],
        "domain, ledger by tag": [f"/ui/domains/{DOMAIN}?tag=task:{t}" for t in tasks],
        "domain, a task left out": [f"/ui/domains/{DOMAIN}?exclude_tag=task:{t}" for t in tasks],
        "domain, a past version": [f"/ui/domains/{DOMAIN}?as_of={v}" for v in pasts],
        "observation": [f"{obs}?key={k}&seed=1" for k in keys],
        "observation, a past version": [f"{obs}?key={k}&as_of={middle}" for k in keys],
        "diff, a task left out": [f"{diff}?from={version}&exclude_tag=task:{t}" for t in tasks],
        "diff, two versions": [f"{diff}?from={v}" for v in pasts],
        # Nothing computes this pair ahead: the page computes it.
        "diff, two versions, not now": [f"{diff}?from={v}&as_of={version - 1}" for v in pasts],
        # Neither version was drawn before: the page decodes two checkpoints first.
        "diff, two far versions": [
            f"{diff}?from={quarter + step // 7 * i}&as_of={3 * quarter + step // 7 * i}"
            for i in range(VARIANTS)
        ],
        "map": [
            f"/ui/domains/{DOMAIN}/map?world=actionpriors/NoiseMaze-v1&seed={i + 1}" for i in range(VARIANTS)
        ],
    }


def _print_disk(path: str) -> None:
    """What the checkpoints past pages start from take on disk, beside the whole database."""
    with closing(sqlite3.connect(path)) as conn:
        sizes = "SELECT count(*), coalesce(sum(length(counts)), 0) FROM checkpoints"
        n, size = conn.execute(sizes).fetchone()
    whole = os.path.getsize(path)
    print(f"{n} checkpoints take {size / 2**20:.0f} MiB of the database's {whole / 2**20:.0f} MiB")


if __name__ == "__main__":
    main()
