"""The Makefile a newcomer meets first: `make` lists the targets, `make run` installs the
runtime only, everything that tests or lints installs every extra (dry runs, no install), and
the test command says in one line what it needs when PostgreSQL is missing."""

import os
import subprocess
import sys
import tomllib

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


def test_run_installs_the_runtime_only_and_test_installs_every_extra() -> None:
    run = make("-n", "-B", "run")
    assert "pip install --quiet -e .\n" in run and "[" not in run.split("pip install --quiet -e .")[1]
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for target in ("test", "lint", "setup"):
        assert f"pip install --quiet -e '.[{','.join(extras)}]'" in make("-n", "-B", target)
    assert "tests/pg_ready.py" in make("-n", "-B", "test")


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
