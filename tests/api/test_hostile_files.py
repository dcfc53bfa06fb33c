"""The CLI never clobbers a file, never writes onto the store itself, and fails in one line
with an exit code per kind of failure."""

import json
import os
import sqlite3
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from priorstore.app import create_app
from priorstore.ops import cli_errors
from priorstore.ops.cli import app as cli
from priorstore.settings import Settings

from .test_hostile_import import GOOD, _arrays, _contribution, _document

runner = CliRunner()


@pytest.fixture
def store(tmp_path: Path) -> tuple[Path, str]:
    """A live SQLite store with one domain and two contributions (its -wal file exists)."""
    path = tmp_path / "store.sqlite"
    url = f"sqlite:///{path}"
    with TestClient(create_app(Settings(database_url=url, access_log=False))) as http:
        http.post("/v1/domains", json={"name": "maze", "actions": list("NSEW")})
        for key in ("a", "b"):
            http.post("/v1/domains/maze/q-functions", json={"observations": [key], "q": [[1, 0, 0, 0]]})
    return path, url


def _run(*args: str) -> tuple[int, str]:
    result = runner.invoke(cli, list(args))
    assert "Traceback" not in result.output
    return result.exit_code, result.stderr


def _one_line_error(code: int, stderr: str, expected_code: int, fragment: str) -> None:
    assert code == expected_code, stderr
    assert stderr.count("\n") == 1 and stderr.startswith("error: ") and fragment in stderr, stderr


def _contributions(path: Path) -> int:
    with sqlite3.connect(path) as conn:
        return conn.execute("SELECT count(*) FROM contributions").fetchone()[0]


def test_export_refuses_an_existing_file_unless_forced(store: tuple[Path, str], tmp_path: Path) -> None:
    _, url = store
    target = tmp_path / "out.json"
    target.write_text("keep me")
    code, stderr = _run("export", "maze", str(target), "--database-url", url)
    _one_line_error(code, stderr, cli_errors.EXIT_TARGET_REFUSED, "--force")
    assert target.read_text() == "keep me"
    assert _run("export", "maze", str(target), "--force", "--database-url", url)[0] == 0
    assert '"priorstore-export/1"' in target.read_text()
    assert [p.name for p in tmp_path.iterdir() if ".partial" in p.name] == []


@pytest.mark.parametrize("suffix", ["", "-wal", "-shm"])
def test_export_and_backup_refuse_the_stores_own_files(
    store: tuple[Path, str], tmp_path: Path, suffix: str
) -> None:
    path, url = store
    own = Path(f"{path}{suffix}")
    own.touch()
    before = own.read_bytes()
    code, stderr = _run("export", "maze", str(own), "--force", "--database-url", url)
    _one_line_error(code, stderr, cli_errors.EXIT_TARGET_REFUSED, "store itself")
    link = tmp_path / f"innocent{suffix}.json"
    link.symlink_to(own)
    code, stderr = _run("export", "maze", str(link), "--force", "--database-url", url)
    _one_line_error(code, stderr, cli_errors.EXIT_TARGET_REFUSED, "store itself")
    code, stderr = _run("backup", str(own), "--force", "--database-url", url)
    _one_line_error(code, stderr, cli_errors.EXIT_TARGET_REFUSED, "store itself")
    assert own.read_bytes() == before
    assert _contributions(path) == 2
    assert _run("verify", "--database-url", url)[0] == 0


def test_the_cli_fails_in_one_line_with_a_code_per_failure(store: tuple[Path, str], tmp_path: Path) -> None:
    _, url = store
    code, stderr = _run("import", str(tmp_path / "missing.json"), "--database-url", url)
    _one_line_error(code, stderr, cli_errors.EXIT_NO_SUCH_FILE, "missing.json")
    code, stderr = _run("export", "maze", str(tmp_path), "--database-url", url)
    _one_line_error(code, stderr, cli_errors.EXIT_TARGET_REFUSED, "directory")
    code, stderr = _run("export", "nowhere", str(tmp_path / "x.json"), "--database-url", url)
    _one_line_error(code, stderr, cli_errors.EXIT_NOT_FOUND, "nowhere")
    bare = tmp_path / "bare.sqlite"
    sqlite3.connect(bare).close()
    code, stderr = _run("verify", "--database-url", f"sqlite:///{bare}")
    _one_line_error(code, stderr, cli_errors.EXIT_NOT_MIGRATED, "priorstore migrate")
    codes = {
        cli_errors.EXIT_NO_SUCH_FILE,
        cli_errors.EXIT_TARGET_REFUSED,
        cli_errors.EXIT_NOT_FOUND,
        cli_errors.EXIT_NOT_MIGRATED,
    }
    assert len(codes) == 4 and codes.isdisjoint({0, 1, 2})


def test_restore_refuses_a_backup_that_does_not_verify_before_replacing_anything(
    store: tuple[Path, str], tmp_path: Path
) -> None:
    path, url = store
    backup = tmp_path / "backup.sqlite"
    assert _run("backup", str(backup), "--database-url", url)[0] == 0
    with sqlite3.connect(backup) as conn:
        conn.execute("UPDATE counts SET count = count + 5")  # counts no longer match the ledger
    target = tmp_path / "target.sqlite"
    target_url = f"sqlite:///{target}"
    assert _run("restore", str(path), "--database-url", target_url)[0] == 0  # a sound one first
    before = _contributions(target)
    code, stderr = _run("restore", str(backup), "--force", "--database-url", target_url)
    assert code == 1 and "does not verify" in stderr
    assert _contributions(target) == before
    assert _run("verify", "--database-url", target_url)[0] == 0
    assert [p for p in os.listdir(tmp_path) if ".restore-" in p] == []


def test_the_cli_streams_an_import_and_refuses_a_corrupt_one_whole(
    store: tuple[Path, str], tmp_path: Path
) -> None:
    _, url = store
    good = _contribution("good1", **GOOD)
    bad = _contribution("bad1", **_arrays(["a"], [0, 0], [0, 1], [4.0, -1.0]))
    corrupt = tmp_path / "corrupt.json"
    corrupt.write_text(json.dumps(_document(good, bad)))
    result = runner.invoke(cli, ["import", str(corrupt), "--database-url", url])
    assert (
        result.exit_code == 1 and "contribution 1 (bad1)" in result.stderr and "delta.count" in result.stderr
    )
    sound = tmp_path / "sound.json"
    sound.write_text(json.dumps(_document(good, _contribution("good2", **GOOD))))
    assert "imported 2" in runner.invoke(cli, ["import", str(sound), "--database-url", url]).output
    assert "imported 0" in runner.invoke(cli, ["import", str(sound), "--database-url", url]).output
    assert _run("verify", "--database-url", url)[0] == 0
