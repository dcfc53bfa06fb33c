"""The compose deployment, checked without a container engine: its file, and its commands
run directly against the local PostgreSQL."""

import json
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import yaml

from ..support import PRIORSTORE, ROOT, free_port, new_postgres_database, running_process


def _compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_compose_runs_postgres_a_replica_a_one_shot_migration_and_two_apis():
    compose = _compose()
    services = compose["services"]
    assert set(services) == {"db", "db-replica", "migrate", "api", "api-2"}
    assert services["db"]["image"].startswith("postgres:")
    assert {"pgdata", "pgreplica"} <= set(compose["volumes"])
    assert any(v.startswith("pgdata:") for v in services["db"]["volumes"])
    assert "pg_isready" in " ".join(services["db"]["healthcheck"]["test"])
    assert services["migrate"]["command"] == ["priorstore", "migrate"]
    assert services["migrate"]["depends_on"]["db"]["condition"] == "service_healthy"
    # The replica: a base backup of `db` with standby settings, as the role the primary's init makes.
    replica = services["db-replica"]
    assert any(v.startswith("pgreplica:") for v in replica["volumes"])
    assert replica["depends_on"]["db"]["condition"] == "service_healthy"
    script = replica["command"][0]
    assert "pg_basebackup -h db -U replicator" in script and " -R " in script
    assert "exec postgres -c hot_standby=on" in script
    init = compose["configs"]["replication-role"]["content"]
    assert "CREATE ROLE replicator WITH REPLICATION LOGIN" in init and "host replication replicator" in init
    assert services["db"]["configs"][0]["target"].startswith("/docker-entrypoint-initdb.d/")
    # Two API processes, each writing to the primary and reading from the replica.
    for name, port in (("api", "8000"), ("api-2", "8001")):
        api = services[name]
        assert api["depends_on"]["migrate"]["condition"] == "service_completed_successfully"
        assert api["ports"] == [f"{port}:8000"]
        assert "/readyz" in " ".join(api["healthcheck"]["test"])
        assert "@db:5432/" in api["environment"]["DATABASE_URL"]
        assert "@db-replica:5432/" in api["environment"]["READ_DATABASE_URL"]
    readme = (ROOT / "README.md").read_text()
    assert "docker compose up" in readme and "localhost:8000" in readme
    operations = (ROOT / "docs" / "operations.md").read_text()
    assert "docker compose up" in operations and "localhost:8000" in operations
    assert "docker compose run --rm api priorstore keys create --role admin" in operations


def _in_env(service: dict, database_url: str) -> dict[str, str]:
    """The service's environment on the local database; its replica is that database too (a
    replica always caught up: tests/system/test_read_replicas.py has a real standby)."""
    replica = {"READ_DATABASE_URL": database_url} if "READ_DATABASE_URL" in service["environment"] else {}
    return {**service["environment"], "DATABASE_URL": database_url, **replica}


def test_compose_commands_work_when_run_directly():
    services = _compose()["services"]
    bin_dir = str(PRIORSTORE.parent)
    with new_postgres_database(migrated=False) as url:
        migrate = services["migrate"]
        done = subprocess.run(
            [str(Path(bin_dir) / migrate["command"][0]), *migrate["command"][1:]],
            env={"PATH": bin_dir, **_in_env(migrate, url)},
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 0, done.stderr
        api = services["api"]
        port = str(free_port())
        command = [
            str(Path(bin_dir) / api["command"][0]),
            *(a if a != "8000" else port for a in api["command"][1:]),
        ]
        with running_process(command, f"http://127.0.0.1:{port}", env=_in_env(api, url)):
            check = [a.replace("8000", port) for a in api["healthcheck"]["test"][1:]]
            assert check[0] == "python"
            probe = subprocess.run([sys.executable, *check[1:]], capture_output=True, timeout=30)
            assert probe.returncode == 0, probe.stderr


def test_the_image_runs_priorstore_serve_on_every_interface():
    dockerfile = (ROOT / "Dockerfile").read_text().splitlines()
    cmd = json.loads(next(line for line in dockerfile if line.startswith("CMD ")).removeprefix("CMD "))
    assert cmd[:2] == ["priorstore", "serve"] and cmd[cmd.index("--host") + 1] == "0.0.0.0"
    assert "EXPOSE 8000" in dockerfile


def test_the_image_installs_the_server_extra_its_command_needs():
    """`pip install .` alone gives the SDK, whose `priorstore` only says it needs the extra."""
    [install] = [line for line in (ROOT / "Dockerfile").read_text().splitlines() if "pip install" in line]
    target = shlex.split(install)[-1]
    extras = set(target.removeprefix(".[").removesuffix("]").split(",")) if target.startswith(".[") else set()
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert "server" in extras and extras <= set(declared), install
