"""How long a command takes to start (issue 21): `priorstore --help`, `priorstore keys list`
on a real store and `actionpriors --help`, against `python -c pass` measured in the same run.

Run: ``.venv/bin/python bench/cli_start.py [--runs N]`` (about 30 s). Each figure is the median
of N runs of a fresh process, as a shell runs it; the target is 0.5 s for `priorstore`.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
TARGET_SECONDS = 0.5


def wall_seconds(command: list[str], env: dict[str, str], runs: int) -> list[float]:
    times = []
    for _ in range(runs):
        started = time.perf_counter()
        subprocess.run(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        times.append(time.perf_counter() - started)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=9)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        url = f"sqlite:///{Path(scratch) / 'store.sqlite'}"
        env = {**os.environ, "DATABASE_URL": url}
        subprocess.run([str(BIN / "priorstore"), "migrate"], env=env, check=True, capture_output=True)
        commands = {
            "python -c pass (baseline)": [sys.executable, "-c", "pass"],
            "priorstore --help": [str(BIN / "priorstore"), "--help"],
            "priorstore keys list": [str(BIN / "priorstore"), "keys", "list"],
            "actionpriors --help": [str(BIN / "actionpriors"), "--help"],
        }
        for command in commands.values():  # warm the file cache and the .pyc files first
            wall_seconds(command, env, 1)
        measured = {name: wall_seconds(command, env, args.runs) for name, command in commands.items()}
    baseline = statistics.median(measured["python -c pass (baseline)"])
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; {args.runs} runs each")
    print(f"{'command':<28} {'median s':>9} {'min s':>7} {'x baseline':>11}  target")
    for name, times in measured.items():
        median = statistics.median(times)
        target = ""
        if name.startswith("priorstore"):
            target = f"<= {TARGET_SECONDS} s: {'met' if median <= TARGET_SECONDS else 'MISSED'}"
        print(f"{name:<28} {median:>9.3f} {min(times):>7.3f} {median / baseline:>11.1f}  {target}")


if __name__ == "__main__":
    main()
