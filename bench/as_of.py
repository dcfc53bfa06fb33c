"""Issue 12's figure: a prior as of a past version on a large ledger, against the current
snapshot of the same domain measured in the same run.

The ledger is CONTRIBUTIONS contributions of KEYS_EACH distinct observations each (1e6
observations in a full run), loaded through `POST /v1/import` (submitting 10,000 requests
one by one would measure ingest, not history), then RETRACTIONS of them are retracted
through the API so the history holds retractions at many versions. Each timed as-of read asks
for a different version, each one version short of a checkpoint, so every one replays the
most a read can (CHECKPOINT_EVERY - 1 versions) and nothing is served from a cache.
"""

from __future__ import annotations

import httpx
import numpy as np

import harness
from actionpriors.client import PriorClient
from figures import Config, Row, median, timed
from harness import tagged_export

CHECKPOINT_EVERY = 1000  # the service's default; a quick run's smaller ledger uses a tenth
RETRACTIONS = 100


def as_of(config: Config) -> list[Row]:
    n_contributions, keys_each = (1_000, 100) if config.quick else (10_000, 100)
    every = CHECKPOINT_EVERY // 10 if config.quick else CHECKPOINT_EVERY
    repeats = max(3, config.repeats)
    rng = np.random.default_rng(1)
    with (
        harness.sqlite_store() as db,
        harness.priorstore(db, CHECKPOINT_EVERY=str(every), ACCESS_LOG="false") as (url, _),
        PriorClient(base_url=url, timeout=600) as client,
    ):
        loaded = httpx.post(
            f"{url}/v1/import", content=tagged_export("history", n_contributions, keys_each), timeout=600
        )
        loaded.raise_for_status()
        for contribution_id in rng.choice(n_contributions, RETRACTIONS, replace=False):
            client.retract("history", int(contribution_id) + 1)
        version = client.get_domain("history").version
        first = timed(lambda: client.snapshot("history", as_of=version - 1))  # builds the checkpoints
        current = median([timed(lambda: client.snapshot("history")) for _ in range(repeats)])
        # The worst case: just before a checkpoint, replaying every - 1 versions.
        worst = range(2 * every - 1, version, every)
        versions = [int(v) for v in rng.choice(worst, min(repeats, len(worst)), replace=False)]
        past = median([timed(lambda v=v: client.snapshot("history", as_of=v)) for v in versions])
        left_out = median(
            [
                timed(lambda v=v: client.snapshot("history", as_of=v, exclude_tags={"task": str(v % 97)}))
                for v in versions
            ]
        )
    observations = n_contributions * keys_each
    ratio = past / current
    return [
        Row(
            f"snapshot as_of (worst case), {n_contributions:,} contributions, {observations:,} observations",
            "<= 2x current snapshot",
            f"{past:.2f} s (first read, building checkpoints: {first:.1f} s)",
            f"current snapshot {current:.2f} s",
            f"{ratio:.2f}x current",
            ratio <= 2.0,
        ),
        Row(
            "snapshot as_of with exclude_tag (leave one task out)",
            "-",
            f"{left_out:.2f} s",
            f"current snapshot {current:.2f} s",
            f"{left_out / current:.2f}x current",
            None,
        ),
    ]
