"""One simulated remote learner: what `run_lifelong` does over HTTP, with its think time.

A learner ensures the shared domain, downloads its snapshot, then runs tasks until told to
stop. A task is `episodes` episodes of `episode_s` seconds of its own work (it sleeps: the
learning is not the store's cost); every `revalidate_every` episodes, the first at the
task's start, it revalidates its snapshot with the ETag (304 when nobody wrote since, else
the new snapshot), it queries `lookups` small sets of priors, and at the task's end it
submits its Q-function (tagged one time in `tagged_every`); one task in `as_of_every` also
reads its prior again as of the version it started with, as a replay would. Every request is
the SDK's own `Call`, sent over one lean keep-alive connection; a 503 (the history lane is
full) is retried after its Retry-After, as the SDK does, and timed from the first attempt.
"""

from __future__ import annotations

import asyncio
import math
import time
import uuid
from collections import Counter, defaultdict
from dataclasses import dataclass, field

import numpy as np

from actionpriors.client.contributions import q_function_calls
from actionpriors.client.domains import create_domain_call, get_domain_call
from actionpriors.client.priors import priors_calls, snapshot_call
from actionpriors.client.transport import Call
from actionpriors.client.types import LedgerFilter
from lean_http import Answer, LeanConnection

ACTIONS = ["N", "S", "E", "W"]
RETRIES = 3  # the SDK's default max_retries
KINDS = (
    "ensure",
    "download",
    "revalidate 304",
    "revalidate 200",
    "look-up",
    "submit",
    "submit tagged",
    "as_of snapshot",
)


@dataclass(frozen=True)
class Mix:
    """What each learner does, and how big it is; printed with every result."""

    observations: int  # keys in the shared domain before the run, the pool tasks draw from
    task_keys: int  # rows of each task's Q-function
    episodes: int  # per task
    episode_s: float  # the learner's own time per episode (simulated)
    revalidate_every: int  # episodes between ETag revalidations
    lookups: int  # prior queries per task
    lookup_keys: int  # keys per query
    tagged_every: int  # one submission in this many carries tags
    as_of_every: int  # one task in this many reads its prior as of its start

    @property
    def task_s(self) -> float:
        return self.episodes * self.episode_s

    def requests_per_task(self) -> float:
        revalidations = -(-self.episodes // self.revalidate_every)
        return revalidations + self.lookups + 1 + 1 / self.as_of_every

    def describe(self) -> str:
        return (
            f"shared domain of {self.observations:,} observations x {len(ACTIONS)} actions; a task is "
            f"{self.episodes} episodes x {1000 * self.episode_s:.0f} ms of the learner's own work "
            f"({self.task_s:.1f} s), an ETag revalidation every {self.revalidate_every} episodes, "
            f"{self.lookups} queries of {self.lookup_keys} keys, one npz Q-function of {self.task_keys} rows "
            f"at its end (tagged 1 in {self.tagged_every}), a snapshot as_of its start 1 in "
            f"{self.as_of_every} tasks: {self.requests_per_task():.2f} requests per task, plus "
            "2 (ensure) + 1 (download) at a learner's start"
        )


@dataclass(frozen=True)
class Pools:
    """Request bodies built once, so the load generator spends its CPU on sending them."""

    plain: list[Call[object]]
    tagged: list[Call[object]]
    lookups: list[Call[object]]

    @classmethod
    def build(cls, mix: Mix, domain: str, rng: np.random.Generator, size: int = 32) -> Pools:
        keys = pool_keys(mix.observations)

        def q_call(tags: dict[str, str] | None) -> Call[object]:
            rows = np.sort(rng.choice(mix.observations, mix.task_keys, replace=False))
            q = rng.normal(size=(mix.task_keys, len(ACTIONS)))
            _, calls = q_function_calls(domain, q, keys[rows], 1.0, "learner task", "npz", tags, 10**9)
            return next(calls)

        lookups = [
            priors_calls(domain, list(keys[rng.choice(mix.observations, mix.lookup_keys)]), "mean", None)[0]
            for _ in range(size)
        ]
        return cls(
            [q_call(None) for _ in range(size)],
            [q_call({"task": f"t{i}", "run": "load-model"}) for i in range(size)],
            lookups,
        )


def pool_keys(observations: int) -> np.ndarray:
    return np.array([f"s{i:07d}" for i in range(observations)])


@dataclass
class Tally:
    """What every learner of one run saw. Latencies and bytes cover the whole run (a learner's
    start included); the rates count only what started inside the measured window, which
    opens once every learner has started (`open_window`) and ends the run."""

    window: tuple[float, float] = (math.inf, math.inf)
    started: int = 0  # learners past their start (ensure and download)
    latencies: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    body_bytes: Counter[str] = field(default_factory=Counter)
    retried_503: Counter[str] = field(default_factory=Counter)
    errors: Counter[str] = field(default_factory=Counter)
    reconnects: Counter[str] = field(default_factory=Counter)  # connections lost mid-request, retried
    unfinished: list[float] = field(default_factory=list)  # seconds waited by requests cut off at the end
    requests_in_window: int = 0
    episodes_in_window: int = 0
    tasks_in_window: int = 0

    def inside(self, moment: float) -> bool:
        return self.window[0] <= moment < self.window[1]

    def open_window(self, seconds: float) -> None:
        now = time.perf_counter()
        self.window = (now, now + seconds)

    def over(self) -> bool:
        return time.perf_counter() >= self.window[1]


def version_of(etag: str) -> int:
    """The domain version an ETag names: `"<domain id>.<epoch>.<version>"`."""
    return int(etag.strip('"').split(".")[2])


class Learner:
    def __init__(
        self, base_url: str, domain: str, mix: Mix, pools: Pools, tally: Tally, rng: np.random.Generator
    ) -> None:
        self.domain, self.mix, self.pools, self.tally, self.rng = domain, mix, pools, tally, rng
        self.connection = LeanConnection(base_url)

    async def send(
        self, kind: str, call: Call[object], ok: tuple[int, ...], extra: dict[str, str] | None = None
    ) -> Answer:
        started = time.perf_counter()
        lost = 0
        try:
            while True:
                try:
                    answer = await self.connection.send(call, extra)
                except (asyncio.IncompleteReadError, ConnectionError):
                    # The server closed the connection (say, its keep-alive timer fired as the
                    # request left): the SDK retries on a new one, with the same Idempotency-Key.
                    self.connection.close()
                    self.tally.reconnects[kind] += 1
                    lost += 1
                    if lost > RETRIES:
                        raise
                    continue
                if answer.status != 503:
                    break
                self.tally.retried_503[kind] += 1
                await asyncio.sleep(float(answer.headers.get("retry-after", "1")))
        except asyncio.CancelledError:  # still waiting when the run's drain ran out
            self.tally.unfinished.append(time.perf_counter() - started)
            raise
        if kind == "revalidate":
            kind = f"revalidate {answer.status}"
        self.tally.latencies[kind].append(1e3 * (time.perf_counter() - started))
        self.tally.body_bytes[kind] += answer.body_bytes
        self.tally.requests_in_window += self.tally.inside(started)
        if answer.status not in ok:
            self.tally.errors[f"{kind} -> {answer.status}"] += 1
        return answer

    async def run(self, start_at: float) -> None:
        """From `start_at` until the tally's window closes."""
        await asyncio.sleep(max(0.0, start_at - time.perf_counter()))
        await self.connection.open()
        try:
            await self._start()
            self.tally.started += 1
            while not self.tally.over():
                if not await self._task():
                    return
        finally:
            self.connection.close()

    async def _start(self) -> None:
        """`ensure_domain` (its POST finds the domain made, then reads it) and the download."""
        await self.send("ensure", create_domain_call(self.domain, ACTIONS, None, "split", ""), (409,))
        await self.send("ensure", get_domain_call(self.domain), (200,))
        self.etag = (await self.send("download", snapshot_call(self.domain, None, "npz"), (200,))).headers[
            "etag"
        ]

    async def _task(self) -> bool:
        """One task; False when the run ended inside it (its submission is then not sent)."""
        mix, tally = self.mix, self.tally
        pinned = version_of(self.etag)
        lookup_at = (
            set(np.linspace(0, mix.episodes - 1, mix.lookups).astype(int).tolist()) if mix.lookups else set()
        )
        for episode in range(mix.episodes):
            if tally.over():
                return False
            if episode % mix.revalidate_every == 0:
                snapshot = snapshot_call(self.domain, None, "npz")
                answer = await self.send("revalidate", snapshot, (200, 304), {"If-None-Match": self.etag})
                self.etag = answer.headers.get("etag", self.etag)
            if episode in lookup_at:
                await self.send("look-up", self._pick(self.pools.lookups), (200,))
            await asyncio.sleep(mix.episode_s)
            tally.episodes_in_window += tally.inside(time.perf_counter())
        if self.rng.random() < 1 / mix.as_of_every:
            past = snapshot_call(self.domain, None, "npz", LedgerFilter.of(pinned, (), None, None))
            await self.send("as_of snapshot", past, (200,))
        tagged = self.rng.random() < 1 / mix.tagged_every
        body = self._pick(self.pools.tagged if tagged else self.pools.plain)
        await self.send(
            "submit tagged" if tagged else "submit", body, (201,), {"Idempotency-Key": uuid.uuid4().hex}
        )
        tally.tasks_in_window += tally.inside(time.perf_counter())
        return True

    def _pick(self, calls: list[Call[object]]) -> Call[object]:
        return calls[int(self.rng.integers(len(calls)))]
