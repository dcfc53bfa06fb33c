"""Issue 25's learner load model: N remote learners sharing one prior at once, against
`priorstore serve` on SQLite and PostgreSQL with 1 and 2 workers, beside the trivial
endpoint's rate and CPU per request measured in the same run; then the cost model (CPU per
request kind, `request_costs`; bytes stored and sent, `storage_cost`).

Run: ``.venv/bin/python bench/learners.py`` (the full matrix: 17 minutes on 2 busy cores),
``--quick`` (a smoke run of every part, 75 s there), ``--json PATH`` to keep the figures; ``bench/run.py
--only learners`` prints its summary rows. What a learner does is `learner_model.Learner`.

In a full run each configuration has a fresh database and server; a quick one shares one per
store, a domain for each learner count. Learners start spread over one task's length; once
the last has its snapshot (how long that took is the herd's time) and half a task more, the
window of `seconds` is measured: requests/s, the learners sustained (learner-equivalents of
episodes done: a learner that waits on the store does fewer), the server's CPU (the
service's processes, and PostgreSQL's backends of the run's database) and peak RSS from
/proc. Latencies per request kind cover the whole run.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import time
from collections.abc import Coroutine, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass
from typing import Any, TypeVar

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import figures
import harness
import load
import request_costs
import storage_cost
from actionpriors.client import PriorClient
from actionpriors.embedded import free_port, server_process
from learner_model import ACTIONS, KINDS, Learner, Mix, Pools, Tally, pool_keys
from md_table import markdown, store_name
from server_usage import PostgresBackends, UsageWindow

SERVER_ENV = {"ACCESS_LOG": "false"}  # as the other benches: the log line's cost is not the store's
TRIVIAL_CONNECTIONS = 16
T = TypeVar("T")


@dataclass(frozen=True)
class Plan:
    mix: Mix
    learners: tuple[int, ...]
    workers: tuple[int, ...]
    stores: tuple[str, ...]
    seconds: float  # the measured window of each run
    herd_limit_s: float  # the longest the window waits for every learner to have started
    drain_s: float  # how long requests in flight at the window's end may take before being cut off
    trivial_seconds: float
    storage: storage_cost.Sizes
    cost_repeats: int  # requests of each kind in the CPU cost model
    quick: bool


FULL = Plan(
    Mix(10_000, 200, 20, 0.1, 10, 2, 8, 4, 20),
    (10, 100, 1000),
    (1, 2),
    ("sqlite", "postgres"),
    15.0,
    30.0,
    10.0,
    4.0,
    storage_cost.FULL,
    cost_repeats=50,
    quick=False,
)
QUICK = Plan(
    Mix(2_000, 100, 10, 0.05, 5, 2, 8, 2, 4),
    (10, 100),
    (1,),
    ("sqlite", "postgres"),
    2.0,
    5.0,
    3.0,
    1.0,
    storage_cost.QUICK,
    cost_repeats=5,
    quick=True,
)


@dataclass(frozen=True)
class Trivial:
    rate: float
    cpu_us_per_request: float


@dataclass(frozen=True)
class KindFigures:
    count: int
    p50_ms: float
    p99_ms: float
    mean_bytes: float
    retried_503: int


@dataclass(frozen=True)
class RunResult:
    store: str
    workers: int
    learners: int
    seconds: float
    requests_per_s: float
    sustained_learners: float
    tasks_per_s: float
    service_cpu_cores: float
    database_cpu_cores: float
    peak_rss_mib: float
    load_generator_cpu_cores: float
    herd_s: float  # from the first learner's start until the last one had its snapshot (or herd_limit_s)
    started: int  # learners that had their snapshot when the window opened
    unfinished: int  # requests still waiting at the end of the drain, cut off
    longest_unfinished_s: float
    kinds: dict[str, KindFigures]
    errors: dict[str, int]
    reconnects: int  # connections the server closed under a request, which was sent again
    trivial: Trivial

    @property
    def cores(self) -> float:
        """The server's CPU during the window: the service's processes and PostgreSQL's backends."""
        return self.service_cpu_cores + self.database_cpu_cores

    @property
    def cpu_us_per_request(self) -> float:
        return 1e6 * self.cores / max(self.requests_per_s, 1e-9)

    @property
    def requests_per_core(self) -> float:
        return 1e6 / self.cpu_us_per_request

    @property
    def learners_per_core(self) -> float:
        return self.sustained_learners / max(self.cores, 1e-9)


@contextmanager
def store_url(store: str) -> Iterator[str]:
    with harness.sqlite_store() if store == "sqlite" else harness.postgres_store() as url:
        yield url


@contextmanager
def trivial_server(workers: int) -> Iterator[tuple[str, int]]:
    """bench/trivial_app.py under uvicorn's command line, which takes --workers."""
    port = free_port()
    command = [sys.executable, "-m", "uvicorn", "trivial_app:app", "--app-dir", str(harness.BENCH)]
    command += ["--port", str(port), "--workers", str(workers), "--log-level", "warning", "--no-access-log"]
    base_url = f"http://127.0.0.1:{port}"
    with server_process(command, f"{base_url}/healthz") as process:
        yield base_url, process.pid


def measure_trivial(workers: int, seconds: float) -> Trivial:
    with trivial_server(workers) as (url, pid):
        before = harness.cpu_seconds(pid)
        result = load.closed_loop(f"{url}/healthz", TRIVIAL_CONNECTIONS, seconds, tool="asyncio")
        cpu = harness.cpu_seconds(pid) - before
    return Trivial(result.rate, 1e6 * cpu / max(1.0, result.rate * seconds))


def seed(url: str, domain: str, mix: Mix, rng: np.random.Generator) -> None:
    """The shared domain with every pool key counted once, so the snapshot is its full size."""
    with PriorClient(base_url=url, timeout=120) as client:
        client.create_domain(domain, ACTIONS)
        client.submit_q_function(
            domain, rng.normal(size=(mix.observations, len(ACTIONS))), pool_keys(mix.observations)
        )


async def drive(
    url: str, pid: int, domain: str, n: int, plan: Plan, backends: PostgresBackends | None
) -> tuple[Tally, dict[str, float]]:
    mix = plan.mix
    rng = np.random.default_rng(n)
    pools = Pools.build(mix, domain, rng)
    begin = time.perf_counter() + 0.2
    tally = Tally()
    learners = [Learner(url, domain, mix, pools, tally, np.random.default_rng([n, i])) for i in range(n)]
    usage = UsageWindow(pid, backends)

    async def watch() -> dict[str, float]:
        """Wait for every learner to start (at most `herd_limit_s`) and half a task more, then
        measure the window; a learner still starting then counts as not sustained."""
        while tally.started < n and time.perf_counter() < begin + plan.herd_limit_s:
            await asyncio.sleep(0.05)
        herd, started = time.perf_counter() - begin, tally.started
        await asyncio.sleep(mix.task_s / 2)
        await asyncio.to_thread(usage.start)
        cpu = time.process_time()
        tally.open_window(plan.seconds)
        while time.perf_counter() < tally.window[1] - 1.0:
            await asyncio.sleep(1.0)
            await asyncio.to_thread(usage.sample)
        await asyncio.sleep(max(0.0, tally.window[1] - time.perf_counter()))
        spent = await asyncio.to_thread(usage.stop)
        cpu = time.process_time() - cpu
        return {**asdict(spent), "load_generator_cpu_s": cpu, "herd_s": herd, "started": started}

    running = [
        asyncio.ensure_future(learner.run(begin + i * mix.task_s / n)) for i, learner in enumerate(learners)
    ]
    watched = await watch()
    _, late = await asyncio.wait(running, timeout=plan.drain_s)  # the requests in flight at the end
    for task in late:
        task.cancel()
    for outcome in await asyncio.gather(*running, return_exceptions=True):
        if isinstance(outcome, Exception):
            raise outcome
    return tally, watched


def run_once(served: Served, n: int, plan: Plan, trivial: Trivial) -> RunResult:
    """N learners on a domain of their own, seeded to the mix's size."""
    domain = f"shared-{n}"
    seed(served.url, domain, plan.mix, np.random.default_rng(0))
    tally, used = _event_loop(drive(served.url, served.pid, domain, n, plan, served.backends))
    seconds = plan.seconds
    kinds = {
        kind: KindFigures(
            len(tally.latencies[kind]),
            float(np.percentile(tally.latencies[kind], 50)),
            float(np.percentile(tally.latencies[kind], 99)),
            tally.body_bytes[kind] / len(tally.latencies[kind]),
            tally.retried_503[kind],
        )
        for kind in KINDS
        if tally.latencies[kind]
    }
    return RunResult(
        served.store,
        served.workers,
        n,
        seconds,
        tally.requests_in_window / seconds,
        tally.episodes_in_window * plan.mix.episode_s / seconds,
        tally.tasks_in_window / seconds,
        used["service_cpu_s"] / seconds,
        used["database_cpu_s"] / seconds,
        used["peak_rss_bytes"] / 2**20,
        used["load_generator_cpu_s"] / seconds,
        used["herd_s"],
        int(used["started"]),
        len(tally.unfinished),
        max(tally.unfinished, default=0.0),
        kinds,
        dict(tally.errors),
        sum(tally.reconnects.values()),
        trivial,
    )


def _event_loop(coroutine: Coroutine[Any, Any, T]) -> T:
    try:
        import uvloop

        return uvloop.run(coroutine)
    except ImportError:
        return asyncio.run(coroutine)


@dataclass(frozen=True)
class Served:
    store: str
    workers: int
    database_url: str
    url: str
    pid: int
    backends: PostgresBackends | None


@contextmanager
def served(store: str, workers: int) -> Iterator[Served]:
    """`priorstore serve` on a fresh database (SQLite file or PostgreSQL database)."""
    with (
        store_url(store) as db,
        harness.priorstore(db, "--workers", str(workers), **SERVER_ENV) as (url, pid),
    ):
        backends = PostgresBackends(db) if store == "postgres" else None
        try:
            yield Served(store, workers, db, url, pid, backends)
        finally:
            if backends is not None:
                backends.close()


def matrix(plan: Plan) -> tuple[list[RunResult], list[request_costs.Costs], list[storage_cost.Measured]]:
    """Every configuration, then the cost model (CPU per request kind, storage). A full run
    gives each configuration and each store's cost model a fresh database and server; a quick
    one runs its learner counts and then the cost model on one server per store."""
    results: list[RunResult] = []
    costs: list[request_costs.Costs] = []
    storage: list[storage_cost.Measured] = []
    for workers in plan.workers:
        print(f"trivial endpoint, {workers} worker(s) ...", file=sys.stderr, flush=True)
        trivial = measure_trivial(workers, plan.trivial_seconds)
        for store in plan.stores:
            with ExitStack() as shared:
                one = shared.enter_context(served(store, workers)) if plan.quick else None
                for n in plan.learners:
                    print(f"{n} learners, {store}, {workers} worker(s) ...", file=sys.stderr, flush=True)
                    with ExitStack() as own:
                        server = one or own.enter_context(served(store, workers))
                        results.append(run_once(server, n, plan, trivial))
                        print(throughput_table(results[-1:]).splitlines()[-1], file=sys.stderr, flush=True)
                if one is not None and workers == plan.workers[-1]:
                    costs.append(cost_model(one, plan, storage))
    for store in plan.stores if not plan.quick else ():
        with served(store, 1) as fresh:
            costs.append(cost_model(fresh, plan, storage))
    return results, costs, storage


def cost_model(server: Served, plan: Plan, storage: list[storage_cost.Measured]) -> request_costs.Costs:
    """CPU per request kind on a domain of the mix's size; the storage series go to `storage`."""
    print(f"cost model, {server.store} ...", file=sys.stderr, flush=True)
    seed(server.url, "costed", plan.mix, np.random.default_rng(0))
    costs = request_costs.measure(
        server.store, server.url, server.pid, server.backends, plan.mix, "costed", plan.cost_repeats
    )
    storage += storage_cost.measure(plan.storage, server.store, (server.database_url, server.url))
    return costs


def stores_available(plan: Plan) -> Plan:
    if "postgres" in plan.stores and not harness.postgres_available():
        print("PostgreSQL is not reachable: its half is skipped", file=sys.stderr)
        return Plan(**{**plan.__dict__, "stores": tuple(s for s in plan.stores if s != "postgres")})
    return plan


def _config(r: RunResult) -> str:
    return f"{store_name(r.store)}, {r.workers}w, {r.learners}"


def throughput_table(results: list[RunResult]) -> str:
    header = (
        "store, workers, learners",
        "sustained learners",
        "req/s",
        "trivial req/s (same run)",
        "server CPU, cores (service + PG)",
        "CPU/req, us (x trivial)",
        "req per core",
        "learners per core",
        "peak RSS",
        "all started in",
        "cut off at the end (waited)",
        "errors, 503 retried, reconnected",
    )
    rows = []
    for r in results:
        retried = sum(k.retried_503 for k in r.kinds.values())
        rows.append(
            (
                _config(r),
                f"{r.sustained_learners:,.0f} ({100 * r.sustained_learners / r.learners:.0f}%)",
                f"{r.requests_per_s:,.0f}",
                f"{r.trivial.rate:,.0f}",
                f"{r.service_cpu_cores:.2f} + {r.database_cpu_cores:.2f}",
                f"{r.cpu_us_per_request:,.0f} ({r.cpu_us_per_request / r.trivial.cpu_us_per_request:.1f}x)",
                f"{r.requests_per_core:,.0f}",
                f"{r.learners_per_core:,.0f}",
                f"{r.peak_rss_mib:,.0f} MiB",
                f"{r.herd_s:.1f} s" if r.started == r.learners else f"{r.started:,} in {r.herd_s:.0f} s",
                f"{r.unfinished} ({r.longest_unfinished_s:.0f} s)" if r.unfinished else "0",
                f"{sum(r.errors.values())}, {retried}, {r.reconnects}",
            )
        )
    return markdown(header, rows)


def latency_table(results: list[RunResult]) -> str:
    header = ("store, workers, learners", *(f"{kind} p50 / p99 ms" for kind in KINDS))
    rows = []
    for r in results:
        cells = []
        for kind in KINDS:
            k = r.kinds.get(kind)
            cells.append(f"{k.p50_ms:.1f} / {k.p99_ms:.0f}" if k else "-")
        rows.append((_config(r), *cells))
    return markdown(header, rows)


def mix_table(results: list[RunResult]) -> str:
    """What was sent: each kind's share of the requests and its mean answer size."""
    totals = {kind: sum(r.kinds[kind].count for r in results if kind in r.kinds) for kind in KINDS}
    sizes = {
        kind: sum(r.kinds[kind].mean_bytes * r.kinds[kind].count for r in results if kind in r.kinds)
        / max(1, totals[kind])
        for kind in KINDS
    }
    everything = max(1, sum(totals.values()))
    rows = [
        (kind, f"{totals[kind]:,}", f"{100 * totals[kind] / everything:.1f}%", f"{sizes[kind]:,.0f}")
        for kind in KINDS
    ]
    return markdown(("request kind", "requests (all runs)", "share", "mean answer bytes"), rows)


def report(
    plan: Plan,
    results: list[RunResult],
    costs: list[request_costs.Costs],
    storage: list[storage_cost.Measured],
) -> str:
    parts = [
        f"mix: {plan.mix.describe()}",
        f"{'one server per store' if plan.quick else 'a fresh database and server per run'}, "
        f"{plan.seconds:.0f} s measured once every learner has started; trivial endpoint: "
        f"{TRIVIAL_CONNECTIONS} keep-alive connections for {plan.trivial_seconds:.0f} s, as many workers",
        "",
        throughput_table(results),
        "",
        latency_table(results),
        "",
        mix_table(results),
        "",
        "server CPU per request, one at a time (service + PostgreSQL backends), and the learners per core it "
        "predicts for this mix when every revalidation is a 304 (quiet) or finds a write since (busy):",
        "",
        request_costs.table(costs, plan.mix, KINDS),
        "",
        storage_cost.table(storage),
        "",
        storage_cost.growth(storage),
        "",
        f"{'quick' if plan.quick else 'full'} run, {os.cpu_count()} cores",
    ]
    return "\n".join(parts)


def figure(config: figures.Config) -> list[figures.Row]:
    """`bench/run.py --only learners`: one summary row per configuration (the tables: `main`)."""
    plan = stores_available(QUICK if config.quick else FULL)
    results, costs, storage = matrix(plan)
    rows = [
        figures.Row(
            f"{r.learners} learners, {_config(r).rsplit(',', 1)[0]}",
            "-",
            f"{r.sustained_learners:,.0f} sustained, {r.requests_per_s:,.0f} req/s, "
            f"{r.learners_per_core:,.0f} learners/core ({r.cores:.2f} cores)",
            f"trivial {r.trivial.rate:,.0f} req/s, {r.trivial.cpu_us_per_request:,.0f} us CPU/req",
            f"{r.cpu_us_per_request / r.trivial.cpu_us_per_request:.1f}x trivial CPU/req",
            None,
        )
        for r in results
    ]
    for c in costs:
        quiet, busy = (1 / c.per_learner_second(plan.mix, changed) for changed in (False, True))
        largest = max(
            (m for m in storage if m.store == c.store and m.series == "observations"),
            key=lambda m: m.observations,
        )
        rows.append(
            figures.Row(
                f"cost model, {c.store}",
                "-",
                f"{quiet:,.0f} / {busy:,.0f} learners per core (quiet / busy domain)",
                f"{largest.total_bytes / largest.observations:,.0f} bytes per observation, snapshot "
                f"{largest.snapshot_bytes / largest.observations:,.0f} bytes per observation",
                "-",
                None,
            )
        )
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small domain, N = 10 and 100, one worker")
    parser.add_argument("--json", help="also write every figure to this file")
    args = parser.parse_args()
    plan = stores_available(QUICK if args.quick else FULL)
    started = time.perf_counter()
    results, costs, storage = matrix(plan)
    print(report(plan, results, costs, storage))
    print(f"{time.perf_counter() - started:.0f} s")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(
                {
                    "quick": plan.quick,
                    "plan": {k: v for k, v in asdict(plan).items() if k != "mix"},
                    "mix": asdict(plan.mix),
                    "runs": [{**asdict(r), "requests_per_core": r.requests_per_core} for r in results],
                    "costs": [asdict(c) for c in costs],
                    "storage": [asdict(s) for s in storage],
                },
                handle,
                indent=1,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
