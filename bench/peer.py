"""The hand-rolled peer of issue 14: Redis hashes, one HINCRBYFLOAT per (key, action).

Measured only where a Redis server answers on localhost (``REDIS_URL``, default
``redis://127.0.0.1:6379/0``) and redis-py is importable: the bench installs nothing.
It counts the same cells the store counts (argmax, ties split) into a hash per key, so the
ratio compares like with like; it keeps no ledger, no idempotency and no retraction.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

import floors

REDIS_URL = os.environ.get("REDIS_URL", "redis://127.0.0.1:6379/0")
PIPELINE = 10_000


def connect() -> Any | None:
    """A client to a live Redis server, or None (no redis-py, or nothing answers)."""
    try:
        import redis
    except ImportError:
        return None
    try:
        client = redis.Redis.from_url(REDIS_URL, socket_connect_timeout=1)
        client.ping()
    except redis.RedisError:
        return None
    return client


def ingest(client: Any, prefix: str, observations: list[str], q: np.ndarray) -> float:
    """Seconds to count a Q-function as pipelined HINCRBYFLOATs."""
    started = time.perf_counter()
    keys, actions, amounts = floors.cells(observations, q)
    for start in range(0, len(keys), PIPELINE):
        pipe = client.pipeline(transaction=False)
        for key, action, amount in zip(
            keys[start : start + PIPELINE],
            actions[start : start + PIPELINE],
            amounts[start : start + PIPELINE],
            strict=True,
        ):
            pipe.hincrbyfloat(prefix + key, action, amount)
        pipe.execute()
    return time.perf_counter() - started


def lookup(client: Any, prefix: str, keys: list[str], n_actions: int, alpha0: float = 1.0) -> float:
    """Seconds to read ``keys``' counts (one pipelined HGETALL each) into mean priors."""
    started = time.perf_counter()
    pipe = client.pipeline(transaction=False)
    for key in keys:
        pipe.hgetall(prefix + key)
    alpha = np.full((len(keys), n_actions), alpha0)
    for i, fields in enumerate(pipe.execute()):
        for action, count in fields.items():
            alpha[i, int(action)] += float(count)
    _ = alpha / alpha.sum(axis=1, keepdims=True)
    return time.perf_counter() - started


def delete_prefixed(client: Any, prefix: str) -> None:
    """Remove the figure's keys (and only those): one UNLINK per 10,000 scanned keys."""
    batch = []
    for key in client.scan_iter(f"{prefix}*", count=PIPELINE):
        batch.append(key)
        if len(batch) == PIPELINE:
            client.unlink(*batch)
            batch.clear()
    if batch:
        client.unlink(*batch)
