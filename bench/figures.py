"""The figures of issue 5, each measured against a baseline taken in the same run.

A figure returns `Row`s; `Config.repeats` runs are taken and the median kept, because the
machine is shared. Every server here is `priorstore serve` or the trivial app, one worker.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

import actionpriors.envs  # noqa: F401  (registers the ids)
import floors
import harness
import load
import peer
from actionpriors import fastloop
from actionpriors.client import PriorClient
from actionpriors.encoders import Occupancy8Encoder
from actionpriors.learner import QLearner, QLearnerConfig
from actionpriors.priors import TablePrior
from actionpriors.remote import RemotePrior
from learner_floor import floor_loop

ACTIONS = ["up", "down", "left", "right"]
CONNECTIONS = 16


@dataclass(frozen=True)
class Config:
    repeats: int
    seconds: float  # per load run
    rows: int  # rows of the ingest figures (1,000,000 in a full run)
    learner_episodes: int
    quick: bool


@dataclass(frozen=True)
class Row:
    figure: str
    target: str
    measured: str
    baseline: str
    ratio: str
    met: bool | None  # None: informational


def median(values: list[float]) -> float:
    return statistics.median(values)


def repeat(config: Config, measure: Callable[[int], float]) -> float:
    return median([measure(r) for r in range(config.repeats)])


def few_key_q(rows: int, seed: int = 0) -> tuple[list[str], np.ndarray]:
    """`rows` rows over 256 keys: the eight-neighbour occupancy codes of a grid world."""
    rng = np.random.default_rng(seed)
    codes = [format(i, "08b") for i in range(256)]
    return [codes[i] for i in rng.integers(0, 256, rows)], rng.normal(size=(rows, 4))


def many_key_q(rows: int, seed: int = 0, prefix: str = "s") -> tuple[list[str], np.ndarray]:
    """`rows` distinct state keys in a random order."""
    rng = np.random.default_rng(seed)
    return [f"{prefix}{i}" for i in rng.permutation(rows)], rng.normal(size=(rows, 4))


def timed(call: Callable[[], object]) -> float:
    started = time.perf_counter()
    call()
    return time.perf_counter() - started


def _floor_sqlite(observations: list[str], q: np.ndarray) -> float:
    with tempfile.TemporaryDirectory() as folder:
        return floors.sqlite_ingest(f"{folder}/floor.sqlite", observations, q)


def ingest_few(config: Config) -> list[Row]:
    observations, q = few_key_q(config.rows)
    floor = repeat(config, lambda r: _floor_sqlite(observations, q))
    rows = []
    with (
        harness.sqlite_store() as db,
        harness.priorstore(db) as (url, _),
        PriorClient(base_url=url) as client,
    ):
        for fmt, limit in (("npz", 1.5), ("json", 4.0)):

            def submit(r: int, fmt: str = fmt) -> float:
                client.create_domain(f"few-{fmt}-{r}", ACTIONS)
                return timed(lambda: client.submit_q_function(f"few-{fmt}-{r}", q, observations, format=fmt))

            seconds = repeat(config, submit)
            ratio = seconds / floor
            met = seconds <= limit and (fmt == "json" or ratio <= 3.0)
            rows.append(
                Row(
                    f"ingest {config.rows:,} rows, 256 keys, {fmt}",
                    f"<= {limit} s" + (", <= 3x floor" if fmt == "npz" else ""),
                    f"{seconds:.2f} s",
                    f"floor {floor:.2f} s",
                    f"{ratio:.1f}x floor",
                    met,
                )
            )
    return rows


def ingest_many_sqlite(config: Config) -> list[Row]:
    observations, q = many_key_q(config.rows)
    floor = repeat(config, lambda r: _floor_sqlite(observations, q))

    def submit(r: int) -> float:
        with harness.sqlite_store() as db, harness.priorstore(db) as (url, _), PriorClient(base_url=url) as c:
            c.create_domain("many", ACTIONS)
            return timed(lambda: c.submit_q_function("many", q, observations))

    seconds = repeat(config, submit)
    rate, floor_rate = config.rows / seconds, config.rows / floor
    return [
        Row(
            f"ingest {config.rows:,} distinct keys, SQLite",
            ">= 300,000 rows/s",
            f"{rate:,.0f} rows/s",
            f"floor {floor_rate:,.0f} rows/s",
            f"{rate / floor_rate:.2f}x floor",
            rate >= 300_000,
        )
    ]


def ingest_many_postgres(config: Config) -> list[Row]:
    target = ">= 150,000 rows/s"
    if not harness.postgres_available():
        return [Row("ingest distinct keys, PostgreSQL", target, "skipped", "no PostgreSQL", "", None)]
    observations, q = many_key_q(config.rows)

    def floor_once(shape: str) -> float:
        with harness.postgres_store() as url:
            return floors.postgres_ingest(url, observations, q, shape)

    def submit(r: int) -> float:
        with (
            harness.postgres_store() as db,
            harness.priorstore(db) as (url, _),
            PriorClient(base_url=url) as c,
        ):
            c.create_domain("many", ACTIONS)
            return timed(lambda: c.submit_q_function("many", q, observations))

    floor = repeat(config, lambda r: floor_once("copy"))
    unnest = repeat(config, lambda r: floor_once("unnest"))
    seconds = repeat(config, submit)
    rate, floor_rate, unnest_rate = (config.rows / s for s in (seconds, floor, unnest))
    return [
        Row(
            f"ingest {config.rows:,} distinct keys, PostgreSQL",
            target,
            f"{rate:,.0f} rows/s",
            f"floor (COPY + upsert) {floor_rate:,.0f} rows/s; unnest upsert {unnest_rate:,.0f}",
            f"{rate / floor_rate:.2f}x floor",
            rate >= 150_000,
        )
    ]


def ingest_into_large(config: Config) -> list[Row]:
    """1M new distinct keys into a domain already holding 1e7, against the same into an empty
    domain of the same store, on SQLite; the two alternate so both see the same neighbours."""
    stored = config.rows * 10
    with harness.sqlite_store() as db, harness.priorstore(db) as (url, _), PriorClient(base_url=url) as c:
        c.create_domain("large", ACTIONS)
        for part in range(10):  # even numbers: the new keys below interleave with them in key order
            keys = [f"k{2 * (part * config.rows + i)}" for i in range(config.rows)]
            c.submit_q_function("large", np.random.default_rng(part).normal(size=(config.rows, 4)), keys)
        new_keys = [f"k{2 * i + 1}" for i in np.random.default_rng(10).permutation(stored)[: config.rows]]
        q = np.random.default_rng(11).normal(size=(config.rows, 4))
        empty, large = [], []
        for r in range(config.repeats):
            c.create_domain(f"empty-{r}", ACTIONS)
            empty.append(timed(lambda r=r: c.submit_q_function(f"empty-{r}", q, new_keys)))
            large.append(timed(lambda: c.submit_q_function("large", q, new_keys)))
    rate_empty, rate_large = config.rows / median(empty), config.rows / median(large)
    return [
        Row(
            f"ingest {config.rows:,} distinct keys into {stored:,} stored, SQLite",
            ">= 0.7x the rate into an empty domain",
            f"{rate_large:,.0f} rows/s",
            f"empty domain {rate_empty:,.0f} rows/s",
            f"{rate_large / rate_empty:.2f}x empty",
            rate_large >= 0.7 * rate_empty,
        )
    ]


def batched_lookup(config: Config) -> list[Row]:
    stored = 100_000
    observations, q = many_key_q(stored, prefix="k")
    asked = observations[:10_000]
    with tempfile.TemporaryDirectory() as folder:
        floors.sqlite_ingest(f"{folder}/floor.sqlite", observations, q)
        floor = median([floors.sqlite_lookup(f"{folder}/floor.sqlite", asked, 4, r) for r in range(15)])
        json_floor = median(
            [floors.sqlite_lookup_json(f"{folder}/floor.sqlite", asked, 4, r) for r in range(15)]
        )
    with (
        harness.sqlite_store() as db,
        harness.priorstore(db) as (url, _),
        PriorClient(base_url=url) as client,
    ):
        client.create_domain("look", ACTIONS)
        client.submit_q_function("look", q, observations)
        client.priors("look", asked, mode="sample", seed=0)  # warm
        samples = [timed(lambda r=r: client.priors("look", asked, mode="sample", seed=r)) for r in range(15)]
    seconds = median(samples)
    return [
        Row(
            "priors/query, 10,000 keys, mode=sample",
            "<= 1.2x floor",
            # The mean shows the stalls a median hides (a garbage collection's full pass: ~100 ms).
            f"{seconds * 1e3:.1f} ms (mean {statistics.mean(samples) * 1e3:.1f} ms)",
            f"floor {json_floor * 1e3:.1f} ms (with IN: {floor * 1e3:.1f} ms)",
            f"{seconds / json_floor:.2f}x floor ({seconds / floor:.2f}x the IN one)",
            seconds <= 1.2 * json_floor,
        )
    ]


def _cpu_per_request(
    pid: int, run: Callable[[], load.LoadResult], seconds: float
) -> tuple[load.LoadResult, float]:
    """A load run, and the server's CPU per request during it in microseconds."""
    before = harness.cpu_seconds(pid)
    result = run()
    return result, 1e6 * (harness.cpu_seconds(pid) - before) / max(1.0, result.rate * seconds)


def small_lookups(config: Config) -> list[Row]:
    """Interleaved with the trivial endpoint's runs, so both see the same neighbours."""
    runs: dict[str, list[tuple[load.LoadResult, float]]] = {"trivial": [], "lookup": [], "revalidate": []}
    with (
        harness.trivial_server() as (trivial_url, trivial_pid),
        harness.sqlite_store() as db,
        harness.priorstore(db) as (url, pid),
        PriorClient(base_url=url) as client,
    ):
        observations, q = many_key_q(1000, prefix="k")
        client.create_domain("small", ACTIONS)
        client.submit_q_function("small", q, observations)
        etag = client.snapshot("small")["etag"]
        snapshot_url, lookup_url = f"{url}/v1/domains/small/snapshot", f"{url}/v1/domains/small/priors?obs=k7"
        for _ in range(config.repeats):
            runs["trivial"].append(
                _cpu_per_request(
                    trivial_pid,
                    lambda: load.closed_loop(f"{trivial_url}/healthz", CONNECTIONS, config.seconds),
                    config.seconds,
                )
            )
            runs["lookup"].append(
                _cpu_per_request(
                    pid, lambda: load.closed_loop(lookup_url, CONNECTIONS, config.seconds), config.seconds
                )
            )
            runs["revalidate"].append(
                _cpu_per_request(
                    pid,
                    lambda: load.closed_loop(
                        snapshot_url, CONNECTIONS, config.seconds, {"If-None-Match": etag}
                    ),
                    config.seconds,
                )
            )
    (trivial, trivial_cpu), (lookup, lookup_cpu), (revalidate, revalidate_cpu) = (
        sorted(runs[k], key=lambda r: r[0].rate)[len(runs[k]) // 2]
        for k in ("trivial", "lookup", "revalidate")
    )
    note = f"trivial {trivial.rate:,.0f} req/s, {trivial_cpu:.0f} us CPU/req"
    return [
        Row(
            f"GET priors?obs=K, {CONNECTIONS} connections ({lookup.tool})",
            ">= 0.5x trivial, <= 2x its CPU/req",
            f"{lookup.rate:,.0f} req/s, p99 {lookup.p99_ms:.1f} ms, {lookup_cpu:.0f} us CPU/req",
            f"{note}; {lookup.tool} {1000 * lookup.client_cpu_s_per_1k:.0f} us CPU/req",
            f"{lookup.rate / trivial.rate:.2f}x trivial, {lookup_cpu / trivial_cpu:.2f}x its CPU",
            lookup.rate >= 0.5 * trivial.rate and lookup_cpu <= 2 * trivial_cpu and not lookup.errors,
        ),
        Row(
            f"snapshot If-None-Match -> 304, {CONNECTIONS} connections",
            ">= 0.6x trivial",
            f"{revalidate.rate:,.0f} req/s, p99 {revalidate.p99_ms:.1f} ms, {revalidate_cpu:.0f} us CPU/req",
            note,
            f"{revalidate.rate / trivial.rate:.2f}x trivial",
            revalidate.rate >= 0.6 * trivial.rate and not revalidate.errors,
        ),
    ]


def scale(config: Config) -> list[Row]:
    """A 1,000-key query's latency with 1,000 observations stored, then with `rows` stored."""
    asked, q_small = many_key_q(1000, seed=1, prefix="a")
    rest, q_rest = many_key_q(config.rows - 1000, seed=2, prefix="b")
    with (
        harness.sqlite_store() as db,
        harness.priorstore(db) as (url, _),
        PriorClient(base_url=url) as client,
    ):
        client.create_domain("scale", ACTIONS)
        client.submit_q_function("scale", q_small, asked)

        def latency() -> float:
            client.priors("scale", asked)
            return median([timed(lambda: client.priors("scale", asked)) for _ in range(30)])

        small = latency()
        client.submit_q_function("scale", q_rest, rest)
        large = latency()
    return [
        Row(
            f"1,000-key query with {config.rows:,} stored",
            "<= 2x the latency with 1,000 stored",
            f"{large * 1e3:.2f} ms",
            f"1,000 stored {small * 1e3:.2f} ms",
            f"{large / small:.2f}x",
            large <= 2 * small,
        )
    ]


def reads_during_writes(config: Config) -> list[Row]:
    """p99 of paced look-ups (a learner population), idle and while a writer streams submissions.

    Measured with one worker (the target) and with two, where reads and writes no longer
    share one interpreter's GIL.
    """
    return [_reads_during_writes(config, workers) for workers in (1, 2)]


def _reads_during_writes(config: Config, workers: int) -> Row:
    rate = 500
    with (
        harness.sqlite_store() as db,
        harness.priorstore(db, "--workers", str(workers)) as (url, _),
        PriorClient(base_url=url) as client,
    ):
        observations, q = many_key_q(1000, prefix="k")
        for name in ("reads", "writes"):
            client.create_domain(name, ACTIONS)
        client.submit_q_function("reads", q, observations)
        target = f"{url}/v1/domains/reads/priors?obs=k7"
        idle, busy, written = [], [], 0
        for _ in range(config.repeats):
            idle.append(load.paced(target, CONNECTIONS, config.seconds, rate).p99_ms)
            writer = subprocess.Popen(
                [sys.executable, str(harness.BENCH / "writer.py"), url, "writes", str(config.seconds + 1)],
                stdout=subprocess.PIPE,
                text=True,
            )
            time.sleep(1.0)  # the writer is streaming before the reads start
            busy.append(load.paced(target, CONNECTIONS, config.seconds, rate).p99_ms)
            written += int(writer.communicate()[0] or 0)
    p_idle, p_busy = median(idle), median(busy)
    bound = 2.0 if workers == 1 else 1.5
    return Row(
        f"look-up p99 at {rate} req/s while a writer streams, {workers} worker{'s' * (workers > 1)}",
        f"<= {bound:g}x idle p99",
        f"{p_busy:.1f} ms ({written / (config.repeats * (config.seconds + 1)):,.0f} rows/s written)",
        f"idle {p_idle:.1f} ms",
        f"{p_busy / p_idle:.2f}x idle",
        p_busy <= bound * p_idle,
    )


def learner(config: Config) -> list[Row]:
    """eps-QPAP on the lattice maze: RemotePrior vs TablePrior, and the Python and compiled
    loops vs the minimal pure-Python loop."""
    env = gym.make("actionpriors/LatticeMaze-v0", task_seed=1)
    encoder = Occupancy8Encoder()
    q_config = QLearnerConfig()
    episodes = config.learner_episodes
    keys = encoder.keys(env.unwrapped.all_observations())
    with (
        harness.sqlite_store() as db,
        harness.priorstore(db) as (url, _),
        PriorClient(base_url=url) as client,
    ):
        client.create_domain("maze", list(env.unwrapped.action_names))
        client.submit_q_function("maze", np.random.default_rng(0).normal(size=(len(keys), 4)), keys)
        remote = RemotePrior(client, "maze")
        table = TablePrior.from_snapshot(client.snapshot("maze"))

        def rate(prior: object, compiled: bool = False) -> float:
            learner = QLearner(4, prior, encoder, q_config, np.random.default_rng(0))
            started = time.perf_counter()
            curve = learner.learn_tabular(env, episodes, seed=0, compiled=compiled)
            return curve.steps.sum() / (time.perf_counter() - started)

        if fastloop.AVAILABLE:
            rate(table, compiled=True)  # compiles (or loads numba's cache) outside the timing
        floor_rates, table_rates, remote_rates, compiled_rates = [], [], [], []
        for _ in range(config.repeats):  # interleaved, so drift on a shared machine hits all alike
            steps, seconds = _timed_floor(env, q_config, episodes)
            floor_rates.append(steps / seconds)
            table_rates.append(rate(table))
            remote_rates.append(rate(remote))
            if fastloop.AVAILABLE:
                compiled_rates.append(rate(table, compiled=True))
    with_table, with_remote, floor = median(table_rates), median(remote_rates), median(floor_rates)
    rows = [
        Row(
            "eps-QPAP with RemotePrior",
            ">= 0.9x TablePrior",
            f"{with_remote / 1e6:.2f} M steps/s",
            f"TablePrior {with_table / 1e6:.2f} M steps/s",
            f"{with_remote / with_table:.2f}x TablePrior",
            with_remote >= 0.9 * with_table,
        ),
        Row(
            "learner inner loop (TablePrior)",
            ">= 0.7x minimal loop",
            f"{with_table / 1e6:.2f} M steps/s",
            f"minimal loop {floor / 1e6:.2f} M steps/s",
            f"{with_table / floor:.2f}x minimal",
            with_table >= 0.7 * floor,
        ),
    ]
    if not compiled_rates:
        skipped = Row("compiled learner loop", ">= 5x minimal loop", "numba not installed", "", "", None)
        return [*rows, skipped]
    compiled = median(compiled_rates)
    return [
        *rows,
        Row(
            "compiled learner loop (TablePrior)",
            ">= 5x minimal loop",
            f"{compiled / 1e6:.2f} M steps/s",
            f"minimal loop {floor / 1e6:.2f} M steps/s",
            f"{compiled / floor:.2f}x minimal",
            compiled >= 5 * floor,
        ),
    ]


def _timed_floor(env: gym.Env, q_config: QLearnerConfig, episodes: int) -> tuple[int, float]:
    started = time.perf_counter()
    steps = floor_loop(env, q_config, episodes)
    return steps, time.perf_counter() - started


def redis_peer(config: Config) -> list[Row]:
    """Our distinct-key ingest and 10k-key read against the Redis peer, in the same run."""
    redis = peer.connect()
    if redis is None:
        return [Row("peer: Redis HINCRBYFLOAT", "informational", "peer skipped", peer.REDIS_URL, "", None)]
    prefix = f"priorstore-bench-{time.time_ns()}:"
    observations, q = many_key_q(config.rows)
    asked = observations[:10_000]
    try:
        peer_ingest = repeat(config, lambda r: peer.ingest(redis, f"{prefix}{r}:", observations, q))
        peer_read = median([peer.lookup(redis, f"{prefix}0:", asked, 4) for _ in range(15)])
    finally:
        peer.delete_prefixed(redis, prefix)
    with harness.sqlite_store() as db, harness.priorstore(db) as (url, _), PriorClient(base_url=url) as c:

        def submit(r: int) -> float:
            c.create_domain(f"peer-{r}", ACTIONS)
            return timed(lambda: c.submit_q_function(f"peer-{r}", q, observations))

        ours_ingest = repeat(config, submit)
        c.priors("peer-0", asked)  # warm
        ours_read = median([timed(lambda: c.priors("peer-0", asked)) for _ in range(15)])
    return [
        Row(
            f"peer: {config.rows:,} distinct keys, Redis HINCRBYFLOAT",
            "informational",
            f"ours (SQLite) {config.rows / ours_ingest:,.0f} rows/s",
            f"Redis {config.rows / peer_ingest:,.0f} rows/s",
            f"{peer_ingest / ours_ingest:.2f}x Redis",
            None,
        ),
        Row(
            "peer: 10,000-key read, Redis HGETALL",
            "informational",
            f"ours {ours_read * 1e3:.1f} ms",
            f"Redis {peer_read * 1e3:.1f} ms",
            f"{peer_read / ours_read:.2f}x Redis",
            None,
        ),
    ]


FIGURES: dict[str, Callable[[Config], list[Row]]] = {
    "ingest-few": ingest_few,
    "ingest-many-sqlite": ingest_many_sqlite,
    "ingest-many-postgres": ingest_many_postgres,
    "ingest-into-large": ingest_into_large,
    "query": batched_lookup,
    "small": small_lookups,
    "scale": scale,
    "reads-during-writes": reads_during_writes,
    "learner": learner,
    "peer-redis": redis_peer,
}
