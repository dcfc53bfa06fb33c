"""The 10,000-key sampled query (issue 25) against its floor, request by request, in one run.

Each round takes one floor (`floors.sqlite_lookup_json`), then one request of every server,
so the machine's load hits all alike; each repeat prints medians and means. Beside the SDK's
figure it prints the HTTP floor: the same request and answer sizes through the same uvicorn
to a route that does nothing (`trivial_app.py`'s ``/echo``), and the service's own request
without the SDK's decoding, and the SDK against the same service keeping no counts tables
in memory (`HOT_TABLE_BYTES=0`: every look-up reads the database), and the SDK against a
service that takes a small write (100 observations, one of them new) before each look-up,
untimed, so that every look-up is the first at its version. ``--before DIR`` adds a service
from another checkout's ``service/`` folder (an A/B of a change).

Run: ``.venv/bin/python bench/query_ab.py --repeats 3 --rounds 21 [--before OTHER/service]``.
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from contextlib import ExitStack

import httpx
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import figures
import floors
import harness
from actionpriors.client import PriorClient
from actionpriors.client.priors import priors_calls
from actionpriors.embedded import free_port

STORED, ASKED = 100_000, 10_000
_FRESH = itertools.count()  # the new observation of each small write


def _served(stack: ExitStack, env: dict[str, str]) -> str:
    """A `priorstore serve` (this checkout's, or the one `env` points PYTHONPATH at)."""
    db = stack.enter_context(harness.sqlite_store())
    port = free_port()
    command = [sys.executable, "-m", "priorstore", "serve", "--port", str(port), "--database-url", db]
    url, _ = stack.enter_context(harness._process(command, port, env))
    return url


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=21)
    parser.add_argument("--before", help="another checkout's service/ folder, measured beside this one")
    args = parser.parse_args()
    observations, q = figures.many_key_q(STORED, prefix="k")
    asked = observations[:ASKED]
    call = priors_calls("look", asked, "sample", 0)[0]
    with ExitStack() as stack:
        folder = stack.enter_context(tempfile.TemporaryDirectory())
        floor_db = f"{folder}/floor.sqlite"
        floors.sqlite_ingest(floor_db, observations, q)
        # The same code with no counts tables kept in memory (`reads.hot_tables`): what a
        # look-up costs at a version it is the first to ask for (a write just moved it).
        servers: dict[str, dict[str, str]] = {
            "after": {},
            "after, no tables": {"HOT_TABLE_BYTES": "0"},
            "after, each just written": {},
        }
        if args.before is not None:
            servers = {"before": {"PYTHONPATH": args.before}, **servers}
        urls = {name: _served(stack, env) for name, env in servers.items()}
        clients = {name: stack.enter_context(PriorClient(base_url=url)) for name, url in urls.items()}
        for client in clients.values():
            client.create_domain("look", figures.ACTIONS)
            client.submit_q_function("look", q, observations)
            client.priors("look", asked, mode="sample", seed=0)  # warm
        answers = [c.priors("look", asked, mode="sample", seed=3) for c in clients.values()]
        assert all(np.array_equal(a.priors, answers[0].priors) for a in answers), "the answers differ"
        trivial = stack.enter_context(httpx.Client(base_url=stack.enter_context(harness.trivial_server())[0]))
        service = stack.enter_context(httpx.Client(base_url=urls["after"]))
        answer_bytes = len(service.post(call.path, content=call.content, headers=call.headers).content)
        load = os.getloadavg()[0]
        print(f"request {len(call.content):,} bytes, answer {answer_bytes:,} bytes; load {load:.1f}")
        echo = {"size": answer_bytes}
        measures: dict[str, Callable[[int], float]] = {  # each gives one request's seconds
            "floor": lambda r: floors.sqlite_lookup_json(floor_db, asked, 4, r),
            "http floor": lambda r: _timed(
                lambda: trivial.post("/echo", params=echo, content=call.content, headers=call.headers)
            ),
            "service, no SDK": lambda r: _timed(
                lambda: service.post(call.path, content=call.content, headers=call.headers)
            ),
            **{
                name: (lambda r, c=c: _timed(lambda: c.priors("look", asked, mode="sample", seed=r)))
                for name, c in clients.items()
            },
        }
        written = clients["after, each just written"]
        look_up = measures["after, each just written"]
        measures["after, each just written"] = lambda r: _written(written, observations, q, r) or look_up(r)
        for repeat in range(args.repeats):
            times: dict[str, list[float]] = {name: [] for name in measures}
            for r in range(args.rounds):
                for name, measure in measures.items():
                    times[name].append(measure(r))
            floor = statistics.median(times.pop("floor"))
            cells = [f"floor {floor * 1e3:.1f} ms"] + [
                f"{name} {statistics.median(t) * 1e3:.1f} ms = {statistics.median(t) / floor:.2f}x "
                f"(mean {statistics.mean(t) * 1e3:.1f})"
                for name, t in times.items()
            ]
            print(f"repeat {repeat}: " + " | ".join(cells), flush=True)
    return 0


def _written(client: PriorClient, observations: list[str], q: np.ndarray, r: int) -> None:
    """A small write, so the next look-up is the first at a new version."""
    start = (r * 100) % (len(observations) - 100)
    fresh = f"new{next(_FRESH)}"
    client.submit_q_function("look", q[start : start + 101], [*observations[start : start + 100], fresh])


def _timed(call: Callable[[], object]) -> float:
    started = time.perf_counter()
    call()
    return time.perf_counter() - started


if __name__ == "__main__":
    raise SystemExit(main())
