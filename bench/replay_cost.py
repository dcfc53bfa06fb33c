"""What keeping a write's first answer costs: small submissions with an Idempotency-Key (whose
answer is stored for replays) against the same without one, in one run on one SQLite store.

Run: ``python bench/replay_cost.py [N]``; prints writes per second of each and their ratio,
and the rate of replays.
"""

import sys
import tempfile
import time
from pathlib import Path

from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.settings import Settings

BODY = {"observations": ["a", "b"], "q": [[1, 0, 0, 0], [0, 0, 2, 0]]}


def rate(http: TestClient, n: int, keyed: bool, prefix: str) -> float:
    start = time.perf_counter()
    for i in range(n):
        headers = {"Idempotency-Key": f"{prefix}-{i}"} if keyed else {}
        assert http.post("/v1/domains/bench/q-functions", json=BODY, headers=headers).status_code == 201
    return n / (time.perf_counter() - start)


def main(n: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(database_url=f"sqlite:///{Path(tmp) / 'store.sqlite'}", access_log=False)
        with TestClient(create_app(settings)) as http:
            http.post("/v1/domains", json={"name": "bench", "actions": ["N", "S", "E", "W"]})
            rate(http, n // 10, True, "warm-up")
            plain, keyed = [], []
            for round_ in range(3):  # interleaved, so drift on a shared machine hits both
                plain.append(rate(http, n, False, ""))
                keyed.append(rate(http, n, True, f"r{round_}"))
            replays = rate(http, n, True, "r0")
    best_plain, best_keyed = max(plain), max(keyed)
    print(f"without a key: {best_plain:.0f} writes/s")
    print(f"with a key (answer kept): {best_keyed:.0f} writes/s")
    print(f"ratio keyed / unkeyed: {best_keyed / best_plain:.2f}")
    print(f"replays: {replays:.0f}/s")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 300)
