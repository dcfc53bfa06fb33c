"""The Makefile a newcomer meets first: `make` lists the targets, `make run` installs the
store's runtime only (the server extra), everything that tests or lints installs every extra
(dry runs, no install), and
the test command says in one line what it needs when PostgreSQL is missing."""

import os
import socket
import subprocess
import sys
import tomllib
from pathlib import Path

from ..support import ROOT, free_port


def make(*args: str) -> str:
    result = subprocess.run(["make", "--no-print-directory", *args], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_make_alone_lists_every_target_in_one_line_each() -> None:
    lines = make().splitlines()
    targets = [line.split()[1] for line in lines]
    assert targets == ["help", "setup", "run", "test", "lint", "bench", "clean"]
    assert all(line.startswith("  make ") and len(line.split()) > 2 for line in lines)


def test_run_installs_the_server_extra_only_and_test_installs_every_extra() -> None:
    run = make("-n", "-B", "run")
    assert "pip install --quiet -e '.[server]'\n" in run and run.count("pip install") == 2  # pip, then it
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for target in ("test", "lint", "setup"):
        assert f"pip install --quiet -e '.[{','.join(extras)}]'" in make("-n", "-B", target)
    assert "tests/pg_ready.py" in make("-n", "-B", "test")


def own_name() -> str:
    """This process's name as /proc gives it (`pytest`, or `python` in an xdist worker)."""
    return Path(f"/proc/{os.getpid()}/comm").read_text().strip()


def test_make_run_takes_a_port_and_host_and_says_when_the_port_is_taken() -> None:
    assert make("-n", "run", "PORT=8001", "HOST=0.0.0.0").endswith("serve --host 0.0.0.0 --port 8001\n")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        env = {**os.environ, "HOST": "ignored.example"}  # only the command line sets it
        result = subprocess.run(
            ["make", "--no-print-directory", "run", f"PORT={port}"],
            cwd=ROOT,
            env={k: v for k, v in env.items() if k not in ("DATABASE_URL", "PRIORSTORE_HOME")},
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert result.returncode != 0
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert errors == [
        f"error: 127.0.0.1:{port} is already in use by {own_name()} (pid {os.getpid()}): "
        "stop it, or choose another port (--port N; make run PORT=N)"
    ]
    assert "priorstore " not in result.stderr.split("error: ")[0]  # no start-up block before it


def test_make_test_runs_in_parallel_then_the_clock_bound_tests_alone() -> None:
    recipe = make("-n", "-B", "test").splitlines()[-2:]
    assert recipe == ['.venv/bin/pytest -n auto -m "not serial"', ".venv/bin/pytest -m serial"]


def pg_ready(**env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "tests/pg_ready.py"],
        cwd=ROOT,
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=30,
    )


def test_the_test_command_says_in_one_line_what_it_needs_without_postgresql() -> None:
    nowhere = f"postgresql+psycopg://postgres@127.0.0.1:{free_port()}/test"
    refused = pg_ready(PRIORSTORE_TEST_PG_URL=nowhere)
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
    assert nowhere in refused.stderr and "PRIORSTORE_TEST_PG=skip" in refused.stderr
    assert "pg_ctlcluster" in refused.stderr
    assert pg_ready(PRIORSTORE_TEST_PG_URL=nowhere, PRIORSTORE_TEST_PG="skip").returncode == 0
    assert pg_ready().returncode == 0  # the suite's own PostgreSQL is up
