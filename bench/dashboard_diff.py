"""The dashboard's diff of two distant versions, timed in process: the bench's domain of
`dashboard.py` (1e6 observations, 1e5 contributions) is imported through a real server,
then `TableCache.diff` of the middle version against now, and against the version before
now, is computed cold (no result kept, no keeper) REPEATS times; the median wall and thread
CPU time are printed (CPU time moves less with a loaded machine's other work).

    .venv/bin/python bench/dashboard_diff.py
    .venv/bin/python bench/dashboard_diff.py --contributions 10000 --keys-each 10   # a quick run
"""

from __future__ import annotations

import argparse
import time

import httpx
import numpy as np

import dashboard
import harness
from priorstore.reads import history
from priorstore.reads.ledger_filters import LedgerFilter
from priorstore.store.db import make_engine
from priorstore.ui.tables import TableCache

EVERY = 1000  # the store's default checkpoint_every
REPEATS = 5


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--contributions", type=int, default=100_000)
    parser.add_argument("--keys-each", type=int, default=10)
    args = parser.parse_args()
    with harness.sqlite_store() as db:
        with (
            harness.priorstore(db, ACCESS_LOG="false", MAX_BODY_BYTES=str(1 << 30)) as (url, _),
            httpx.Client(base_url=url, timeout=3600) as http,
        ):
            dashboard._load(http, args.contributions, args.keys_each)
        engine = make_engine(db, 5000, pool_size=2)
        history.build_all_checkpoints(engine, dashboard.DOMAIN, EVERY)
        cache = TableCache()
        live = cache.live(engine, dashboard.DOMAIN, EVERY)
        version = live.record.version
        past = cache.figures(engine, dashboard.DOMAIN, LedgerFilter(as_of=version // 2), EVERY)
        near = cache.figures(engine, dashboard.DOMAIN, LedgerFilter(as_of=version - 1), EVERY)
        for name, after in (("the middle version against now", live), ("against now - 1", near)):
            wall, cpu = [], []
            for _ in range(REPEATS):
                started, used = time.perf_counter(), time.thread_time()
                TableCache().diff(past, after)  # cold: no page or keeper computed it before
                wall.append(time.perf_counter() - started)
                cpu.append(time.thread_time() - used)
            print(f"{name:32} wall {np.median(wall) * 1000:6.0f} ms  cpu {np.median(cpu) * 1000:6.0f} ms")
        engine.dispose()


if __name__ == "__main__":
    main()
