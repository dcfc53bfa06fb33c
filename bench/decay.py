"""What decay by version costs: decayed reads of a large domain against the undecayed reads
of the same counts, in one run on one SQLite store.

Two domains hold the same N_CONTRIBUTIONS contributions of KEYS_EACH distinct observations
each (1e4 x 100 = 1e6 observations in a full run), each loaded in one import: `plain`
without a half-life, `decay` with half_life=HALF_LIFE, which keeps forward-decayed counts at
write time (`counting.forward_decay`). Each read is timed cold: the snapshot cache is off.
The look-ups are timed in rounds that take each in turn (`LOOK_UPS` of them), so their
ratios hold on a loaded machine.

- own half-life: a live read of `decay` by its own half-life reads its decayed counts;
- another half-life, or as of a past version: the ledger is replayed (`history.read`);
- a half-life asked of `plain`: the first such look-ups replay the whole ledger while they
  fill in its key index (`reads.key_index`); each is timed until it is complete, then the
  look-up is timed with the others.

Run: ``python bench/decay.py [--quick]``; prints the medians and their ratios to the
undecayed read (the issue's bound is 2x), and what the decayed counts cost an import.
"""

import statistics
import sys
import tempfile
import time
from collections.abc import Callable

import orjson
from fastapi.testclient import TestClient
from sqlalchemy import text

from harness import tagged_export
from priorstore.app import create_app
from priorstore.settings import Settings

HALF_LIFE = 1000.0
KEYS = {"obs": ["o00000-000", "o00001-000", "nowhere"]}
LOOK_UPS = 200  # rounds of the four look-ups


def _median(read: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        read()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _interleaved(reads: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Each read's median over `repeats` rounds that take every read in turn, after one round
    unmeasured: a change of load on the machine lands on all of them alike, not on one."""
    times: dict[str, list[float]] = {name: [] for name in reads}
    for round_ in range(repeats + 1):
        for name, read in reads.items():
            start = time.perf_counter()
            read()
            if round_:
                times[name].append(time.perf_counter() - start)
    return {name: statistics.median(measured) for name, measured in times.items()}


def _imported(http: TestClient, document: bytes) -> float:
    start = time.perf_counter()
    loaded = http.post("/v1/import", content=document)
    assert loaded.status_code in (200, 201), loaded.text
    return time.perf_counter() - start


def main(quick: bool) -> None:
    n_contributions, keys_each, repeats = (1_000, 100, 3) if quick else (10_000, 100, 3)
    export = orjson.loads(tagged_export("plain", n_contributions, keys_each))
    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(
            database_url=f"sqlite:///{tmp}/store.sqlite",
            access_log=False,
            snapshot_cache_bytes=0,  # every read computed afresh
            max_body_bytes=1 << 31,
        )
        with TestClient(create_app(settings)) as http:
            plain_import = _imported(http, orjson.dumps(export))
            export["domain"] = {**export["domain"], "name": "decay", "half_life": HALF_LIFE}
            decay_import = _imported(http, orjson.dumps(export))
            version = http.get("/v1/domains/decay").json()["version"]
            print(
                f"import of {n_contributions:,} contributions "
                f"({n_contributions * keys_each:,} observations): undecayed {plain_import:.2f} s, "
                f"with a half-life {decay_import:.2f} s, "
                f"ratio {decay_import / plain_import:.2f}"
            )

            def get(path: str, domain: str, **params: object) -> Callable[[], None]:
                def read() -> None:
                    response = http.get(f"/v1/domains/{domain}/{path}", params=params)
                    assert response.status_code == 200, response.text

                return read

            for format in ("json", "npz"):
                base = _median(get("snapshot", "plain", format=format), repeats)
                own = _median(get("snapshot", "decay", format=format), repeats)
                other = _median(get("snapshot", "decay", format=format, half_life=HALF_LIFE / 2), repeats)
                print(
                    f"snapshot ({format}): undecayed {base:.2f} s; own half-life {own:.2f} s "
                    f"(ratio {own / base:.2f}); half_life={HALF_LIFE / 2:g} (replayed) {other:.2f} s "
                    f"(ratio {other / base:.2f})"
                )
            asked = get("priors", "plain", **KEYS, half_life=HALF_LIFE / 2)
            filling = []
            while not filling or _keys_pending(http, "plain") != 0:
                filling.append(_median(asked, 1))
            print(
                f"look-up of 3 keys, half_life={HALF_LIFE / 2:g} asked of the domain without one: "
                f"{len(filling)} look-ups filled its key index in "
                f"{', '.join(f'{t:.2f}' for t in filling)} s"
            )
            look_ups = {
                "asked": asked,
                "base": get("priors", "plain", **KEYS),
                "own": get("priors", "decay", **KEYS),
                "other": get("priors", "decay", **KEYS, half_life=HALF_LIFE / 2),
                "past": get("priors", "decay", **KEYS, as_of=version - 1),
            }
            times = _interleaved(look_ups, LOOK_UPS)
            base, own, other, past, asked_time = (
                times[name] for name in ("base", "own", "other", "past", "asked")
            )
            print(
                f"look-up of 3 keys: undecayed {base * 1e3:.2f} ms; own half-life {own * 1e3:.2f} ms "
                f"(ratio {own / base:.2f}); half_life={HALF_LIFE / 2:g} {other * 1e3:.1f} ms "
                f"(ratio {other / base:.2f}); as_of={version - 1} {past * 1e3:.1f} ms "
                f"(ratio {past / base:.2f}); half_life={HALF_LIFE / 2:g} asked of the domain "
                f"without one, indexed {asked_time * 1e3:.1f} ms (ratio {asked_time / base:.2f})"
            )


def _keys_pending(http: TestClient, domain: str) -> int | None:
    """How far the domain's key index is (`models.Domain.keys_pending`), read off its database."""
    with http.app.state.engine.connect() as conn:
        query = text("SELECT keys_pending FROM domains WHERE name = :name")
        return conn.execute(query, {"name": domain}).scalar()


if __name__ == "__main__":
    main("--quick" in sys.argv[1:])
