"""The benchmark suite of issues 5 and 12: every figure, its target, and a ratio against a baseline
measured in the same run (the in-process floor, the trivial endpoint, the minimal loop).

Run: ``.venv/bin/python bench/run.py`` (about 5 minutes), ``--quick`` for a smoke run with
smaller inputs, ``--only NAME`` for one figure. Needs PostgreSQL at 127.0.0.1:5432 (user
postgres, trust) for the PostgreSQL figure, else it is skipped; uses `wrk` when installed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import as_of
import figures
import heavy
import history_lanes
import learners
import load

FIGURES = {
    **figures.FIGURES,
    **heavy.FIGURES,
    "as-of": as_of.as_of,
    "history-lanes": history_lanes.history_lanes,
    "learners": learners.figure,
}
QUICK = figures.Config(repeats=1, seconds=2.0, rows=200_000, learner_episodes=60, quick=True)
FULL = figures.Config(repeats=3, seconds=5.0, rows=1_000_000, learner_episodes=300, quick=False)


def table(rows: list[figures.Row]) -> str:
    header = ("figure", "target", "measured (median)", "baseline (same run)", "ratio", "met")
    cells = [header] + [
        (r.figure, r.target, r.measured, r.baseline, r.ratio, {True: "yes", False: "NO", None: "-"}[r.met])
        for r in rows
    ]
    widths = [max(len(row[i]) for row in cells) for i in range(len(header))]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) + " |" for row in cells]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one repeat, 200k-row ingests, short loads")
    parser.add_argument("--only", choices=sorted(FIGURES), help="run one figure")
    args = parser.parse_args()
    config = QUICK if args.quick else FULL
    if not load.have_wrk():
        print("wrk is not installed (apt-get install wrk): using the asyncio load generator", file=sys.stderr)
    names = [args.only] if args.only else list(FIGURES)
    rows: list[figures.Row] = []
    started = time.perf_counter()
    for name in names:
        print(f"measuring {name} ...", file=sys.stderr, flush=True)
        rows.extend(FIGURES[name](config))
    print(table(rows))
    print(
        f"\n{'quick' if config.quick else 'full'} run, {config.repeats} repeat(s), {os.cpu_count()} cores, "
        f"load generator {'wrk' if load.have_wrk() else 'asyncio'}, {time.perf_counter() - started:.0f} s",
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
