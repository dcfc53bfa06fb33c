"""What decay by version costs: a decayed snapshot of a large domain against the undecayed
snapshot of the same domain, in one run on one SQLite store.

The domain holds N_CONTRIBUTIONS contributions of KEYS_EACH distinct observations each (1e4 x
100 = 1e6 observations in a full run), loaded in one import. Each read is timed cold: the
snapshot cache is off, and the decayed one replays every live contribution's delta with its
weight (`reads.decay`), where the undecayed one reads the live counts table.

Run: ``python bench/decay.py [--quick]``; prints both medians and their ratio (the issue's
bound is 2x), and the same for a look-up of a few keys right after a write.
"""

import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from fastapi.testclient import TestClient

from harness import tagged_export
from priorstore.app import create_app
from priorstore.settings import Settings

HALF_LIFE = 1000.0


def _median(read: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        read()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main(quick: bool) -> None:
    n_contributions, keys_each, repeats = (1_000, 100, 3) if quick else (10_000, 100, 3)
    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(
            database_url=f"sqlite:///{Path(tmp) / 'store.sqlite'}",
            access_log=False,
            snapshot_cache_bytes=0,  # every read computed afresh
            max_body_bytes=1 << 31,
        )
        with TestClient(create_app(settings)) as http:
            loaded = http.post("/v1/import", content=tagged_export("decay", n_contributions, keys_each))
            assert loaded.status_code in (200, 201), loaded.text

            def snapshot(**params: object) -> None:
                response = http.get("/v1/domains/decay/snapshot", params=params)
                assert response.status_code == 200, response.text

            for format in ("json", "npz"):
                plain = _median(lambda f=format: snapshot(format=f), repeats)
                decayed = _median(lambda f=format: snapshot(format=f, half_life=HALF_LIFE), repeats)
                print(
                    f"snapshot ({format}) of {n_contributions * keys_each:,} observations, "
                    f"{n_contributions:,} contributions: undecayed {plain:.2f} s, "
                    f"decayed (half_life={HALF_LIFE:g}) {decayed:.2f} s, ratio {decayed / plain:.2f}"
                )
            keys = {"obs": ["o00000-000", "o00001-000", "nowhere"]}
            plain = _median(lambda: http.get("/v1/domains/decay/priors", params=keys), 20)
            decayed = _median(
                lambda: http.get("/v1/domains/decay/priors", params={**keys, "half_life": HALF_LIFE}), repeats
            )
            print(
                f"look-up of 3 keys: undecayed {plain * 1e3:.2f} ms, decayed {decayed * 1e3:.0f} ms "
                "(each decayed look-up replays the ledger)"
            )


if __name__ == "__main__":
    main("--quick" in sys.argv[1:])
