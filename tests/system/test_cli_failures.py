"""Every command through every documented failure, as real processes: each prints exactly one
line, `error: ...`, exits with the code docs/operations.md gives that failure, and changes
nothing (no file appears where it ran, no store is created, migrated or written)."""

import hashlib
import os
import socket
import sqlite3
import subprocess
import sys
from contextlib import closing
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.ops import cli_errors
from priorstore.settings import Settings

from ..support import (
    PRIORSTORE,
    cli_in_process,
    free_port,
    new_postgres_database,
    one_line_error,
    running_server,
)
from ..support import priorstore_cli as run

DATABASE_COMMANDS = [
    ["serve"],
    ["migrate"],
    ["verify"],
    ["export", "maze", "{out}"],
    ["import", "{export}"],
    ["keys", "create", "--role", "admin"],
    ["keys", "list"],
    ["keys", "revoke", "0123abcd"],
    ["renew-epochs"],
    ["backup", "{out}"],
    ["restore", "{backup}"],
]
READ_ONLY = [["verify"], ["keys", "list"], ["keys", "revoke", "0123abcd"], ["export", "maze", "{out}"]]
READ_ONLY += [["renew-epochs"]]
UNREACHABLE = "postgresql://postgres@127.0.0.1:{closed_port}/nowhere"


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """A store with a domain, its backup and export, a tampered copy, and files that are not stores."""
    root = tmp_path_factory.mktemp("files")
    store = root / "store.sqlite"
    with TestClient(create_app(Settings(database_url=f"sqlite:///{store}", access_log=False))) as http:
        http.post("/v1/domains", json={"name": "maze", "actions": list("NSEW")})
        http.post("/v1/domains/maze/q-functions", json={"observations": ["a"], "q": [[1, 0, 0, 0]]})
    for args in (["backup", str(root / "backup.sqlite")], ["export", "maze", str(root / "maze.json")]):
        assert run(*args, "--database-url", f"sqlite:///{store}", cwd=root).returncode == 0
    tampered = root / "tampered.sqlite"
    tampered.write_bytes((root / "backup.sqlite").read_bytes())
    # Both in WAL mode, as every store is: opening one in another mode switches it (a header byte).
    with closing(sqlite3.connect(tampered)) as conn, conn:
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("UPDATE counts SET count = count + 1")
    with closing(sqlite3.connect(root / "bare.sqlite")) as conn:  # a SQLite database, no schema
        conn.execute("PRAGMA journal_mode=WAL")
    (root / "junk.sqlite").write_bytes(b"not a database at all" * 100)
    (root / "existing.json").write_text("{}")
    (root / "a-directory").mkdir()
    with socket.socket() as probe:  # a port nothing listens on: PostgreSQL refuses at once
        probe.bind(("127.0.0.1", 0))
        closed_port = probe.getsockname()[1]
    return {
        "root": str(root),
        "store": str(store),
        "backup": str(root / "backup.sqlite"),
        "export": str(root / "maze.json"),
        "tampered": str(tampered),
        "bare": str(root / "bare.sqlite"),
        "junk": str(root / "junk.sqlite"),
        "existing": str(root / "existing.json"),
        "directory": str(root / "a-directory"),
        "missing": str(root / "missing.sqlite"),
        "closed_port": str(closed_port),
    }


def fingerprint(root: Path) -> dict[str, str]:
    return {
        str(path.relative_to(root)): hashlib.sha256(path.read_bytes()).hexdigest()
        for path in sorted(root.rglob("*"))
        if path.is_file()
    }


def fails(
    files: dict[str, str],
    cwd: Path,
    args: list[str],
    code: int,
    needle: str = "",
    env: dict[str, str] | None = None,
) -> str:
    """Run a command that must fail: one `error:` line, `code`, and nothing changed anywhere."""
    root = Path(files["root"])
    before = fingerprint(root)
    filled = [arg.format(out=cwd / "out.json", **files) for arg in args]
    result = run(*filled, cwd=cwd, env={k: v.format(**files) for k, v in (env or {}).items()})
    lines = result.stderr.strip().splitlines()
    assert result.returncode == code, (filled, result.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), (filled, result.stderr)
    assert needle in lines[0], (filled, lines[0])
    assert list(cwd.iterdir()) == [], (filled, list(cwd.iterdir()))
    assert fingerprint(root) == before, filled
    return lines[0]


def ids(commands: list[list[str]]) -> list[str]:
    return [" ".join(arg for arg in command if not arg.startswith("{")) for command in commands]


@pytest.mark.parametrize("command", DATABASE_COMMANDS, ids=ids(DATABASE_COMMANDS))
def test_a_bad_setting_stops_every_command_in_one_line(files, tmp_path: Path, command: list[str]) -> None:
    line = fails(
        files,
        tmp_path,
        command,
        cli_errors.EXIT_USAGE,
        "DATABASE_URL",
        {"DATABASE_URL": "mysql://u:s3cret@h/db"},
    )
    assert "mysql://" in line and "s3cret" not in line
    flag = "REQUIRE_AUTH" if command == ["serve"] else "MAX_BODY_BYTES"
    fails(
        files,
        tmp_path,
        command,
        cli_errors.EXIT_USAGE,
        flag,
        {"REQUIRE_AUTH": "maybe", "MAX_BODY_BYTES": "-5"},
    )


@pytest.mark.parametrize(
    ("url", "needle"),
    [
        ("notaurl", "not a database URL"),
        ("postgresql+psycopg2://postgres@127.0.0.1/test", "postgresql+psycopg2:// is not supported"),
        ("sqlite:relative.sqlite", "three slashes"),
    ],
)
def test_a_bad_database_url_says_what_is_accepted(files, tmp_path: Path, url: str, needle: str) -> None:
    line = fails(files, tmp_path, ["verify", "--database-url", url], cli_errors.EXIT_USAGE, needle)
    assert "sqlite:///relative/path.sqlite" in line  # what is accepted


@pytest.mark.parametrize(
    ("name", "value"), [("REQUIRE_AUTH", "maybe"), ("AUTH_CACHE_SECONDS", "abc"), ("MAX_BODY_BYTES", "-5")]
)
def test_a_bad_setting_names_itself_and_its_value(files, tmp_path: Path, name: str, value: str) -> None:
    fails(files, tmp_path, ["keys", "list"], cli_errors.EXIT_USAGE, f"{name}='{value}'", {name: value})


@pytest.mark.parametrize(
    ("env", "needle"),
    [
        ({"READ_DATABASE_URL": "postgresql://u:hunter2@h/db,mysql://u:hunter2@h/db"}, "READ_DATABASE_URL"),
        (
            {"READ_DATABASE_URL": "postgresql://u:hunter2@h/db"},
            "needs DATABASE_URL on PostgreSQL",
        ),  # a check across
        ({"METRICS_TOKEN": "hunter2"}, "METRICS_TOKEN"),
    ],
)
def test_a_bad_secret_setting_is_named_but_never_shown(files, tmp_path: Path, env, needle: str) -> None:
    line = fails(
        files, tmp_path, ["keys", "list", "--database-url", "sqlite:///{root}/store.sqlite"], 2, needle, env
    )
    assert "hunter2" not in line


def test_usage_errors_are_one_line(files, tmp_path: Path) -> None:
    fails(files, tmp_path, ["verify", "--bogus"], cli_errors.EXIT_USAGE, "--bogus")
    fails(files, tmp_path, ["keys", "create"], cli_errors.EXIT_USAGE, "--role")
    fails(files, tmp_path, ["serve", "--port", "x"], cli_errors.EXIT_USAGE, "--port")
    fails(files, tmp_path, ["serve", "--port", "99999"], cli_errors.EXIT_USAGE, "--port")


@pytest.mark.parametrize("command", READ_ONLY, ids=ids(READ_ONLY))
def test_a_missing_store_is_exit_3_and_is_not_created(files, tmp_path: Path, command: list[str]) -> None:
    fails(files, tmp_path, [*command, "--database-url", "sqlite:///{missing}"], cli_errors.EXIT_NO_SUCH_FILE)
    assert not Path(files["missing"]).exists()


@pytest.mark.parametrize("command", READ_ONLY, ids=ids(READ_ONLY))
def test_a_database_without_the_schema_is_exit_6(files, tmp_path: Path, command: list[str]) -> None:
    fails(files, tmp_path, [*command, "--database-url", "sqlite:///{bare}"], cli_errors.EXIT_NOT_MIGRATED)


@pytest.mark.parametrize(
    "command",
    [c for c in DATABASE_COMMANDS if c[0] not in ("backup", "restore")],
    ids=ids([c for c in DATABASE_COMMANDS if c[0] not in ("backup", "restore")]),
)
def test_an_unreachable_database_is_exit_7(files, tmp_path: Path, command: list[str]) -> None:
    line = fails(
        files, tmp_path, [*command, "--database-url", UNREACHABLE], cli_errors.EXIT_DATABASE_UNAVAILABLE
    )
    assert "postgresql" in line or "database" in line


def test_missing_input_files_are_exit_3(files, tmp_path: Path) -> None:
    store = ["--database-url", "sqlite:///{store}"]
    fails(files, tmp_path, ["import", "{missing}", *store], cli_errors.EXIT_NO_SUCH_FILE, "missing.sqlite")
    fails(files, tmp_path, ["restore", "{missing}", *store], cli_errors.EXIT_NO_SUCH_FILE, "no backup")
    fails(files, tmp_path, ["backup", "{out}", "--database-url", "sqlite:///{missing}"], 3, "no store")


def test_refused_targets_are_exit_4(files, tmp_path: Path) -> None:
    store = ["--database-url", "sqlite:///{store}"]
    refused = cli_errors.EXIT_TARGET_REFUSED
    fails(files, tmp_path, ["export", "maze", "{existing}", *store], refused, "--force")
    fails(files, tmp_path, ["export", "maze", "{directory}", *store], refused, "directory")
    fails(files, tmp_path, ["backup", "{existing}", *store], refused, "--force")
    fails(files, tmp_path, ["backup", "{directory}", "--force", *store], refused, "directory")
    for own in ("{store}", "{store}-wal", "{store}-shm"):
        fails(files, tmp_path, ["backup", own, "--force", *store], refused, "store itself")
        fails(files, tmp_path, ["export", "maze", own, "--force", *store], refused, "store itself")
    fails(files, tmp_path, ["restore", "{backup}", *store], refused, "--force")
    fails(files, tmp_path, ["restore", "{store}", "--force", *store], refused, "same file")


def test_unknown_domains_and_keys_are_exit_5(files, tmp_path: Path) -> None:
    store = ["--database-url", "sqlite:///{store}"]
    fails(files, tmp_path, ["export", "nowhere", "{out}", *store], cli_errors.EXIT_NOT_FOUND, "nowhere")
    fails(files, tmp_path, ["keys", "revoke", "0123abcd", *store], cli_errors.EXIT_NOT_FOUND, "0123abcd")


def test_refusals_of_content_are_exit_1(files, tmp_path: Path) -> None:
    store = ["--database-url", "sqlite:///{store}"]
    fails(files, tmp_path, ["restore", "{junk}", *store], cli_errors.EXIT_REFUSED, "not a SQLite database")
    fails(files, tmp_path, ["import", "{junk}", *store], cli_errors.EXIT_REFUSED)
    postgres = ["--database-url", UNREACHABLE]
    fails(files, tmp_path, ["backup", "{out}", *postgres], cli_errors.EXIT_REFUSED, "pg_dump")
    fails(files, tmp_path, ["restore", "{backup}", *postgres], cli_errors.EXIT_REFUSED, "pg_restore")


def test_a_verify_mismatch_reports_then_fails_in_one_line(files, tmp_path: Path) -> None:
    before = Path(files["tampered"]).read_bytes()
    result = run("verify", "--database-url", f"sqlite:///{files['tampered']}", cwd=tmp_path)
    assert result.returncode == cli_errors.EXIT_REFUSED
    assert "maze: MISMATCH (1 observation)" in result.stdout
    assert result.stderr.strip().splitlines() == ["error: counts differ from the ledger in maze"]
    assert Path(files["tampered"]).read_bytes() == before


def test_serve_refuses_before_it_creates_migrates_or_prints_anything(files, tmp_path: Path) -> None:
    fails(files, tmp_path, ["serve", "--host", "0.0.0.0"], cli_errors.EXIT_USAGE, "without API keys")
    with socket.socket() as taken:
        taken.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        port = free_port()
        taken.bind(("127.0.0.1", port))
        taken.listen()
        line = fails(files, tmp_path, ["serve", "--port", str(port)], cli_errors.EXIT_PORT_UNAVAILABLE)
    name = Path(f"/proc/{os.getpid()}/comm").read_text().strip()
    assert f"127.0.0.1:{port} is already in use by {name} (pid {os.getpid()})" in line
    assert "PORT=" in line


def test_the_exit_codes_are_distinct_and_documented() -> None:
    codes = [getattr(cli_errors, name) for name in dir(cli_errors) if name.startswith("EXIT_")]
    assert sorted(codes) == list(range(1, 9))
    operations = (Path(__file__).resolve().parents[2] / "docs" / "operations.md").read_text()
    table = operations.split("## Exit codes", 1)[1].split("\n## ", 1)[0]
    for code in codes:
        assert f"\n| {code} | " in table


def test_every_spelling_of_postgresql_reaches_the_one_driver(tmp_path: Path) -> None:
    with new_postgres_database(migrated=False) as url:
        rest = url.split("://", 1)[1]
        assert run("migrate", "--database-url", f"postgres://{rest}", cwd=tmp_path).returncode == 0
        for scheme in ("postgresql", "postgresql+psycopg"):
            result = run("keys", "list", "--database-url", f"{scheme}://{rest}", cwd=tmp_path)
            assert result.returncode == 0, result.stderr
            assert result.stdout.startswith("no keys")


ACTIONPRIORS = PRIORSTORE.parent / "actionpriors"


@pytest.mark.parametrize(
    "args",
    [
        ["experiment", "nope"],  # no such experiment
        ["experiment", "lattice", "--bogus"],  # no such option
        ["experiment", "claims", "--prior-use", "explore"],  # an option the experiment refuses
        ["experiment", "lattice", "--prior-use", "sometimes"],  # no such prior use
        ["experiment", "lattice", "--pseudocount-per-action", "0"],
        ["experiment", "lattice", "--replay", "missing.json"],
        ["experiment", "lattice", "--quick", "--store-url", "http://127.0.0.1:9"],  # nothing listens
        ["experiment", "lattice", "--quick", "--store-url", "notaurl"],
    ],
)
def test_every_actionpriors_failure_is_one_error_line_with_exit_code_2(
    args: list[str], tmp_path: Path
) -> None:
    actionpriors_fails([str(ACTIONPRIORS), *args], tmp_path)


def actionpriors_fails(command: list[str], cwd: Path) -> str:
    """Run an `actionpriors` command that must fail: one `error:` line, exit code 2, nothing written."""
    done = subprocess.run(command, capture_output=True, text=True, cwd=cwd, timeout=60)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    assert not list(cwd.iterdir())  # nothing written: no results, no store
    return lines[0]


def test_a_store_that_refuses_the_key_stops_a_run_before_it_writes(tmp_path: Path) -> None:
    database_url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    assert run("migrate", "--database-url", database_url, cwd=tmp_path).returncode == 0
    created = run("keys", "create", "--role", "admin", "--database-url", database_url, cwd=tmp_path)
    admin = created.stdout.strip()
    cwd = tmp_path / "run"
    cwd.mkdir()
    with running_server(database_url) as url:
        experiment = [str(ACTIONPRIORS), "experiment", "lattice", "--quick", "--store-url", url]
        for key in ([], ["--api-key", "ps_not_a_key"]):
            assert "refused the key" in actionpriors_fails([*experiment, *key], cwd)
        listed = httpx.get(f"{url}/v1/domains", headers={"Authorization": f"Bearer {admin}"})
        assert listed.status_code == 200 and listed.json()["domains"] == []


@pytest.mark.parametrize("name", ["features", "backoff", "transfer"])
def test_an_experiment_without_its_extra_names_the_extra_in_one_line(name: str, tmp_path: Path) -> None:
    """As on an interpreter without MiniGrid: its import fails, as an uninstalled package's does."""
    hide_minigrid = (
        "import sys; sys.modules['minigrid'] = None; sys.argv = ['actionpriors', *sys.argv[1:]]; "
        "from actionpriors.__main__ import main; main()"
    )
    command = [sys.executable, "-c", hide_minigrid, "experiment", name, "--quick"]
    assert "pip install 'action-priors[minigrid]'" in actionpriors_fails(command, tmp_path)


def test_the_cli_fails_in_one_line_with_a_code_per_failure(
    sqlite_store: tuple[Path, str], tmp_path: Path
) -> None:
    _, url = sqlite_store
    code, stderr = cli_in_process("import", str(tmp_path / "missing.json"), "--database-url", url)
    one_line_error(code, stderr, cli_errors.EXIT_NO_SUCH_FILE, "missing.json")
    code, stderr = cli_in_process("export", "maze", str(tmp_path), "--database-url", url)
    one_line_error(code, stderr, cli_errors.EXIT_TARGET_REFUSED, "directory")
    code, stderr = cli_in_process("export", "nowhere", str(tmp_path / "x.json"), "--database-url", url)
    one_line_error(code, stderr, cli_errors.EXIT_NOT_FOUND, "nowhere")
    bare = tmp_path / "bare.sqlite"
    sqlite3.connect(bare).close()
    code, stderr = cli_in_process("verify", "--database-url", f"sqlite:///{bare}")
    one_line_error(code, stderr, cli_errors.EXIT_NOT_MIGRATED, "priorstore migrate")
    codes = {
        cli_errors.EXIT_NO_SUCH_FILE,
        cli_errors.EXIT_TARGET_REFUSED,
        cli_errors.EXIT_NOT_FOUND,
        cli_errors.EXIT_NOT_MIGRATED,
    }
    assert len(codes) == 4 and codes.isdisjoint({0, 1, 2})
