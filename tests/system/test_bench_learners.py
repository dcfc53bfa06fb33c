"""The learner load model's quick run (`bench/learners.py --quick`), as docs/scaling.md
tells a reader to run it: real servers on SQLite and PostgreSQL, every configuration of
the quick plan measured without one failed request, and a cost model that adds up."""

import json
import subprocess
import sys
from pathlib import Path

from ..support import ROOT


def test_the_quick_load_model_measures_every_configuration_and_states_its_costs(tmp_path: Path) -> None:
    figures = tmp_path / "learners.json"
    command = [sys.executable, "bench/learners.py", "--quick", "--json", str(figures)]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    for heading in (
        "mix: shared domain of",
        "sustained learners",
        "revalidate 304 p50 / p99 ms",
        "learners per core",
    ):
        assert heading in done.stdout, heading

    found = json.loads(figures.read_text())
    plan, runs = found["plan"], found["runs"]
    assert found["quick"] and set(plan["stores"]) == {"sqlite", "postgres"}  # the suite's PostgreSQL is up
    assert [(r["store"], r["workers"], r["learners"]) for r in runs] == [
        (store, workers, n)
        for workers in plan["workers"]
        for store in plan["stores"]
        for n in plan["learners"]
    ]
    for run in runs:
        assert run["errors"] == {}, run  # however loaded, no request failed
        assert 0 <= run["sustained_learners"] <= run["learners"] and run["requests_per_s"] > 0
        assert run["service_cpu_cores"] > 0 and run["peak_rss_mib"] > 0 and run["trivial"]["rate"] > 0
        assert (run["database_cpu_cores"] > 0) == (run["store"] == "postgres")  # PG's own backends count
        kinds = run["kinds"]
        assert kinds.get("revalidate 304", {"mean_bytes": 0})["mean_bytes"] == 0  # a 304 has no body
        if "revalidate 200" in kinds:  # a 200 is the whole snapshot
            assert kinds["revalidate 200"]["mean_bytes"] == kinds["download"]["mean_bytes"]
    for light in (r for r in runs if r["learners"] == min(plan["learners"])):
        # A few learners go through the whole cycle: every one starts, then revalidates (a 304
        # before anybody wrote, a 200 after), looks priors up and submits.
        kinds, n = light["kinds"], light["learners"]
        assert kinds["ensure"]["count"] == 2 * n and kinds["download"]["count"] == n
        for kind in ("revalidate 304", "revalidate 200", "look-up"):
            assert kinds[kind]["count"] > 0, kind
        assert (
            kinds.get("submit", {"count": 0})["count"] + kinds.get("submit tagged", {"count": 0})["count"] > 0
        )

    assert [c["store"] for c in found["costs"]] == plan["stores"]
    for costs in found["costs"]:
        assert all(ms >= 0 for ms in costs["cpu_ms"].values()), costs

    for store in plan["stores"]:
        sized = sorted(
            (m for m in found["storage"] if m["store"] == store and m["series"] == "observations"),
            key=lambda m: m["observations"],
        )
        small, large = sized[0], sized[-1]
        grown = large["observations"] / small["observations"]
        # A snapshot's bytes follow its observations: ten times the observations, about ten times the bytes.
        assert 0.8 * grown <= large["snapshot_bytes"] / small["snapshot_bytes"] <= 1.2 * grown
        assert large["cells"] == large["observations"] and sum(large["table_bytes"].values()) > 0
        ledger = [m for m in found["storage"] if m["store"] == store and m["series"] == "ledger"]
        assert [m["contributions"] for m in ledger] == plan["storage"]["ledger"]
        assert ledger[1]["table_bytes"]["contributions"] > ledger[0]["table_bytes"]["contributions"]
