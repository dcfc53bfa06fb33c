"""The CLI sets no silent traps: read-only commands never create a store, the first key
cannot lock the store's owner out, and no command clobbers a file or writes onto the store itself."""

import subprocess
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text

from priorstore.ops import cli_errors
from priorstore.ops.cli import EXIT_USAGE
from priorstore.store import api_keys
from priorstore.store.db import make_engine

from ..support import cli_in_process, contributions_in_file, free_port, new_postgres_database, one_line_error
from ..support import priorstore_cli as priorstore

READ_ONLY = [["verify"], ["keys", "list"], ["export", "maze", "maze.json"]]


def assert_one_line_refusal(result: subprocess.CompletedProcess[str], code: int, *needles: str) -> None:
    assert result.returncode == code, result
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    for needle in needles:
        assert needle in result.stderr


@pytest.mark.parametrize("command", READ_ONLY, ids=" ".join)
def test_a_read_only_command_elsewhere_creates_nothing_and_names_the_path(
    tmp_path: Path, command: list[str]
) -> None:
    result = priorstore(*command, cwd=tmp_path)
    assert_one_line_refusal(
        result, cli_errors.EXIT_NO_SUCH_FILE, f"no store at {tmp_path / 'data' / 'priorstore.sqlite'}"
    )
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", READ_ONLY, ids=" ".join)
def test_priorstore_home_is_one_store_wherever_the_command_runs(tmp_path: Path, command: list[str]) -> None:
    home, elsewhere = tmp_path / "home", tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {"PRIORSTORE_HOME": str(home)}
    assert_one_line_refusal(
        priorstore(*command, cwd=elsewhere, env=env),
        cli_errors.EXIT_NO_SUCH_FILE,
        str(home / "priorstore.sqlite"),
    )
    assert not home.exists()

    assert priorstore("migrate", cwd=tmp_path, env=env).returncode == 0
    result = priorstore(*command, cwd=elsewhere, env=env)
    if command[0] == "export":  # the store is found; it just has no such domain
        assert "maze" in result.stderr + result.stdout
    else:
        assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in home.iterdir())[0] == "priorstore.sqlite"


def test_a_postgresql_database_without_the_schema_is_refused_untouched(tmp_path: Path) -> None:
    with new_postgres_database(migrated=False) as url:
        result = priorstore("verify", "--database-url", url, cwd=tmp_path)
        assert_one_line_refusal(
            result, cli_errors.EXIT_NOT_MIGRATED, "no priorstore schema", url.rsplit("/", 1)[1]
        )
        engine = create_engine(url)
        with engine.connect() as conn:
            tables = conn.execute(text("SELECT count(*) FROM pg_tables WHERE schemaname = 'public'")).scalar()
        engine.dispose()
        assert tables == 0


def test_an_unreachable_postgresql_is_one_line(tmp_path: Path) -> None:
    url = f"postgresql+psycopg://postgres@127.0.0.1:{free_port()}/nowhere"
    assert_one_line_refusal(
        priorstore("keys", "list", "--database-url", url, cwd=tmp_path),
        cli_errors.EXIT_DATABASE_UNAVAILABLE,
        "cannot open",
    )


def test_the_first_key_must_be_an_admin_unless_forced(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    for role, domain in [("reader", []), ("writer", []), ("admin", ["--domain", "maze"])]:
        refused = priorstore("keys", "create", "--role", role, *domain, "--database-url", url, cwd=tmp_path)
        assert_one_line_refusal(
            refused, EXIT_USAGE, "no admin key", "priorstore keys create --role admin", "--force"
        )
        assert refused.stdout == ""
    assert list(tmp_path.iterdir()) == []  # refused: not even an empty store was created

    priorstore("migrate", "--database-url", url, cwd=tmp_path)
    refused = priorstore("keys", "create", "--role", "reader", "--database-url", url, cwd=tmp_path)
    assert_one_line_refusal(refused, EXIT_USAGE, "no admin key")
    engine = make_engine(url)
    assert api_keys.list_all(engine) == []  # refused on an existing store too: auth still off

    admin = priorstore("keys", "create", "--role", "admin", "--database-url", url, cwd=tmp_path)
    assert admin.returncode == 0 and admin.stdout.startswith("ps_")
    assert "auth is now ON for every caller" in admin.stderr
    reader = priorstore("keys", "create", "--role", "reader", "--database-url", url, cwd=tmp_path)
    assert reader.returncode == 0 and "auth is now ON" not in reader.stderr
    assert [k.role for k in api_keys.list_all(engine)] == ["admin", "reader"]
    engine.dispose()


def test_force_makes_a_reader_the_first_key(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    forced = priorstore("keys", "create", "--role", "reader", "--force", "--database-url", url, cwd=tmp_path)
    assert forced.returncode == 0 and forced.stdout.startswith("ps_")
    assert "auth is now ON" in forced.stderr
    engine = make_engine(url)
    assert [k.role for k in api_keys.list_all(engine)] == ["reader"]
    engine.dispose()


def test_a_file_that_is_not_a_store_is_one_line_and_left_as_it_was(tmp_path: Path) -> None:
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not a database at all" * 100)
    result = priorstore("verify", "--database-url", f"sqlite:///{junk}", cwd=tmp_path)
    assert_one_line_refusal(
        result, cli_errors.EXIT_DATABASE_UNAVAILABLE, f"cannot open the store at {junk}", "not a database"
    )
    assert junk.read_bytes() == b"not a database at all" * 100


def test_export_refuses_an_existing_file_unless_forced(
    sqlite_store: tuple[Path, str], tmp_path: Path
) -> None:
    _, url = sqlite_store
    target = tmp_path / "out.json"
    target.write_text("keep me")
    code, stderr = cli_in_process("export", "maze", str(target), "--database-url", url)
    one_line_error(code, stderr, cli_errors.EXIT_TARGET_REFUSED, "--force")
    assert target.read_text() == "keep me"
    assert cli_in_process("export", "maze", str(target), "--force", "--database-url", url)[0] == 0
    assert '"priorstore-export/1"' in target.read_text()
    assert [p.name for p in tmp_path.iterdir() if ".partial" in p.name] == []


@pytest.mark.parametrize("suffix", ["", "-wal", "-shm"])
def test_export_and_backup_refuse_the_stores_own_files(
    sqlite_store: tuple[Path, str], tmp_path: Path, suffix: str
) -> None:
    path, url = sqlite_store
    own = Path(f"{path}{suffix}")
    own.touch()
    before = own.read_bytes()
    code, stderr = cli_in_process("export", "maze", str(own), "--force", "--database-url", url)
    one_line_error(code, stderr, cli_errors.EXIT_TARGET_REFUSED, "store itself")
    link = tmp_path / f"innocent{suffix}.json"
    link.symlink_to(own)
    code, stderr = cli_in_process("export", "maze", str(link), "--force", "--database-url", url)
    one_line_error(code, stderr, cli_errors.EXIT_TARGET_REFUSED, "store itself")
    code, stderr = cli_in_process("backup", str(own), "--force", "--database-url", url)
    one_line_error(code, stderr, cli_errors.EXIT_TARGET_REFUSED, "store itself")
    assert own.read_bytes() == before
    assert contributions_in_file(path) == 2
    assert cli_in_process("verify", "--database-url", url)[0] == 0
