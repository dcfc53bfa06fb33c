"""What a newcomer sees first: the block `priorstore serve` prints, GET /v1/info, and the SDK's
`info()` all state the same facts (URL, docs, database, schema revision, auth and why,
workers), and none of them shows a password or a key."""

import os
import subprocess
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from actionpriors import PriorClient
from priorstore.app import create_app
from priorstore.settings import Settings
from priorstore.store import api_keys
from priorstore.store.db import make_engine
from priorstore.store.migrate import head_revision, upgrade_to_head

from ..support import PRIORSTORE, free_port, new_postgres_database


def serve_until_ready(args: list[str], cwd: Path, env: dict[str, str] | None = None) -> tuple[str, str]:
    """Run `priorstore serve` until it answers, stop it, and return its stderr and its info."""
    port = free_port()
    process = subprocess.Popen(
        [str(PRIORSTORE), "serve", "--port", str(port), *args],
        cwd=cwd,
        env={**os.environ, **(env or {})},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    info = ""
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not info:
            try:
                answer = httpx.get(f"http://127.0.0.1:{port}/v1/info", timeout=1)
                info = answer.text if answer.status_code in (200, 401) else ""
            except httpx.TransportError:
                time.sleep(0.1)
    finally:
        process.terminate()
        _, stderr = process.communicate(timeout=30)
    assert info, stderr
    return stderr, info


def block_of(stderr: str) -> dict[str, str]:
    """The start-up block's `name  value` lines, which come before uvicorn's first line."""
    head = stderr.split("INFO:", 1)[0]
    assert head.startswith("priorstore "), stderr
    lines = [line.split(None, 1) for line in head.splitlines()[1:] if line.strip()]
    return {name: value for name, value in lines}


def test_the_startup_block_states_the_sqlite_store_before_uvicorn_starts(tmp_path: Path) -> None:
    stderr, _ = serve_until_ready(["--workers", "1"], cwd=tmp_path)
    block = block_of(stderr)
    assert block["url"].startswith("http://127.0.0.1:")
    assert block["docs"] == block["url"] + "/docs"
    assert block["database"] == str(tmp_path / "data" / "priorstore.sqlite")  # absolute
    assert block["schema"] == f"{head_revision('sqlite://')} (head)"
    assert block["auth"].startswith("off: no API key exists")
    assert block["workers"] == "1"
    assert stderr.index("priorstore ") < stderr.index("Uvicorn running on")


def test_the_startup_block_says_why_auth_is_on(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 's.sqlite'}"
    stderr, _ = serve_until_ready(["--database-url", url, "--require-auth"], cwd=tmp_path)
    assert block_of(stderr)["auth"].startswith("on: --require-auth")

    upgrade_to_head(url)
    engine = make_engine(url)
    api_keys.create(engine, "admin")
    engine.dispose()
    stderr, info = serve_until_ready(["--database-url", url, "--workers", "2"], cwd=tmp_path)
    block = block_of(stderr)
    assert block["auth"].startswith("on: API keys have been created")
    assert block["workers"] == "2"
    assert "unauthorized" in info  # and /v1/info itself then needs a key


def test_a_postgresql_store_shows_host_and_database_but_never_the_password(tmp_path: Path) -> None:
    with new_postgres_database() as url:
        secret_url = url.replace("postgres@", "postgres:s3cret-pw@")
        stderr, info = serve_until_ready(["--database-url", secret_url], cwd=tmp_path)
    database = block_of(stderr)["database"]
    assert database == "postgresql://postgres@127.0.0.1:5432/" + url.rsplit("/", 1)[1]
    assert "s3cret-pw" not in stderr and "s3cret-pw" not in info
    assert httpx.Response(200, content=info).json()["database"] == database


def test_info_and_the_sdk_state_the_same_facts_as_the_block(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    with TestClient(create_app(Settings(database_url=url))) as http:
        with PriorClient(http_client=http) as client:
            info = client.info()
        assert info.database == str(tmp_path / "store.sqlite")
        assert info.schema_revision == info.schema_head == head_revision(url)
        assert (info.auth, info.workers) == (False, 1)
        api_keys.create(http.app.state.engine, "admin")  # type: ignore[attr-defined]
        time.sleep(1.1)  # the auth state is cached for AUTH_CACHE_SECONDS
        assert http.get("/v1/info").json()["error"]["type"] == "unauthorized"


@pytest.mark.parametrize("home_is_set", [True, False])
def test_priorstore_home_picks_the_default_store(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, home_is_set: bool
) -> None:
    monkeypatch.delenv("DATABASE_URL", raising=False)
    if home_is_set:
        monkeypatch.setenv("PRIORSTORE_HOME", str(tmp_path / "home"))
        assert Settings().database_url == f"sqlite:///{tmp_path / 'home' / 'priorstore.sqlite'}"
    else:
        monkeypatch.delenv("PRIORSTORE_HOME", raising=False)
        assert Settings().database_url == "sqlite:///./data/priorstore.sqlite"
