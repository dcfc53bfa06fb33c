"""The CPU each request kind of the learner mix costs the server, one request at a time, and
the learners per core that predicts: the cost model's per-request half.

Each kind is sent `repeats` times in a row on one keep-alive connection against a domain of
the mix's size; the server's CPU (its processes, plus PostgreSQL's backends of its database)
is read from /proc around them. A snapshot of a version nobody has read yet is costed as a
submission followed by that snapshot, less a submission's own cost: it is what a
revalidation costs once somebody wrote since.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable
from dataclasses import dataclass

import httpx
import numpy as np

import harness
from actionpriors.client.domains import create_domain_call, get_domain_call
from actionpriors.client.priors import snapshot_call
from actionpriors.client.transport import Call
from actionpriors.client.types import LedgerFilter
from learner_model import ACTIONS, Mix, Pools, version_of
from md_table import markdown, store_name
from server_usage import PostgresBackends


@dataclass(frozen=True)
class Costs:
    store: str
    cpu_ms: dict[str, float]  # per request kind: service + PostgreSQL backends

    def per_learner_second(self, mix: Mix, changed: bool) -> float:
        """CPU seconds one learner costs per second of its time; `changed`: every
        revalidation finds a write since (a busy domain), else every one is a 304."""
        revalidations = -(-mix.episodes // mix.revalidate_every)
        revalidation = self.cpu_ms["revalidate 200" if changed else "revalidate 304"]
        submit = (1 - 1 / mix.tagged_every) * self.cpu_ms["submit"] + self.cpu_ms[
            "submit tagged"
        ] / mix.tagged_every
        task_ms = (
            revalidations * revalidation
            + mix.lookups * self.cpu_ms["look-up"]
            + submit
            + self.cpu_ms["as_of snapshot"] / mix.as_of_every
        )
        return task_ms / 1e3 / mix.task_s


class _Sender:
    def __init__(self, url: str, pid: int, backends: PostgresBackends | None) -> None:
        self.http = httpx.Client(base_url=url, timeout=120)
        self.pid, self.backends = pid, backends

    def send(self, call: Call[object], extra: dict[str, str] | None = None) -> httpx.Response:
        params = {k: v for k, v in (call.params or {}).items() if v not in (None, [])}
        headers = {**call.headers, **(extra or {})}
        answer = self.http.request(
            call.method, call.path, params=params, content=call.content, headers=headers
        )
        if answer.status_code >= 400 and answer.status_code != 409:
            raise RuntimeError(f"{call.method} {call.path}: {answer.status_code} {answer.text[:200]}")
        return answer

    def cpu(self) -> float:
        database = sum(self.backends.cpu().values()) if self.backends is not None else 0.0
        return harness.cpu_seconds(self.pid) + database

    def cost_ms(self, repeats: int, request: Callable[[int], object]) -> float:
        """Server CPU per call of `request`, in ms (backends that quit meanwhile drop out:
        the pool keeps them for the run)."""
        before = self.cpu()
        for i in range(repeats):
            request(i)
        return 1e3 * (self.cpu() - before) / repeats


def measure(
    store: str, url: str, pid: int, backends: PostgresBackends | None, mix: Mix, domain: str, repeats: int
) -> Costs:
    """Every kind against `domain`, which must already hold the mix's observations."""
    pools = Pools.build(mix, domain, np.random.default_rng(7))
    sender = _Sender(url, pid, backends)
    key = {"Idempotency-Key": ""}

    def submit(i: int, tagged: bool = False) -> httpx.Response:
        key["Idempotency-Key"] = uuid.uuid4().hex
        return sender.send((pools.tagged if tagged else pools.plain)[i % len(pools.plain)], key)

    def fresh_snapshot(i: int) -> None:
        submit(i)
        sender.send(snapshot_call(domain, None, "npz"))

    def as_of(i: int) -> None:
        version = version_of(sender.send(snapshot_call(domain, None, "npz")).headers["etag"])
        sender.send(snapshot_call(domain, None, "npz", LedgerFilter.of(version - 1 - i, (), None, None)))

    try:
        sender.send(snapshot_call(domain, None, "npz"))  # the current version's body is cached
        etag = sender.send(snapshot_call(domain, None, "npz")).headers["etag"]
        cpu = {
            "ensure": sender.cost_ms(
                repeats,
                lambda i: (
                    sender.send(create_domain_call(domain, ACTIONS, None, "split", "")),
                    sender.send(get_domain_call(domain)),
                ),
            ),
            "download": sender.cost_ms(repeats, lambda i: sender.send(snapshot_call(domain, None, "npz"))),
            "revalidate 304": sender.cost_ms(
                repeats, lambda i: sender.send(snapshot_call(domain, etag, "npz"))
            ),
            "look-up": sender.cost_ms(repeats, lambda i: sender.send(pools.lookups[i % len(pools.lookups)])),
            "submit": sender.cost_ms(repeats, submit),
            "submit tagged": sender.cost_ms(repeats, lambda i: submit(i, tagged=True)),
        }
        # Differences of two measurements, each to a clock tick (10 ms) over `repeats` calls:
        # a cheap kind can come out below zero, which is noise, so it is read as zero.
        cpu["revalidate 200"] = max(0.0, sender.cost_ms(repeats, fresh_snapshot) - cpu["submit"])
        # The current snapshot (cached after its first read) is in every as_of call: take it out.
        cpu["as_of snapshot"] = max(0.0, sender.cost_ms(repeats, as_of) - cpu["download"])
    finally:
        sender.http.close()
    return Costs(store, cpu)


def table(costs: list[Costs], mix: Mix, kinds: tuple[str, ...]) -> str:
    header = ("store", *(f"{kind} ms" for kind in kinds), "learners per core (quiet / busy domain)")
    rows = []
    for c in costs:
        quiet, busy = (1 / c.per_learner_second(mix, changed) for changed in (False, True))
        name = store_name(c.store)
        rows.append((name, *(f"{c.cpu_ms[k]:.2f}" for k in kinds), f"{quiet:,.0f} / {busy:,.0f}"))
    return markdown(header, rows)
