"""Shared fixtures: every API test runs on a fresh SQLite file and on the local PostgreSQL."""

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from actionpriors.client import PriorClient
from priorstore.app import create_app
from priorstore.settings import Settings

from .pg_ready import PG_SKIPPED, unreachable
from .support import new_postgres_database

TABLES = "api_keys, counts, contributions, domains"
#: Tests that time a server against the wall clock (a request's latency under a slow body, how
#: long a shutdown takes, probes' p99 under a burst) or measure its memory: `make test` runs
#: them alone, after the parallel run, not beside it.
SERIAL = (
    "tests/system/test_shutdown.py",
    "tests/system/test_hostile_limits.py",
    "tests/system/test_history_lane.py",
    "tests/system/test_key_memory.py",
)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "serial: run alone, not beside other pytest-xdist workers")
    message = unreachable()
    if message:
        raise pytest.UsageError(message)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.nodeid.startswith(SERIAL):
            item.add_marker(pytest.mark.serial)


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    """One migrated database for the whole run; `database_url` empties it per test."""
    with new_postgres_database() as url:
        yield url


@pytest.fixture(params=["sqlite"] if PG_SKIPPED else ["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path) -> str:
    """A fresh, empty store: a new SQLite file, or the run's PostgreSQL database emptied."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'store.sqlite'}"
    url = request.getfixturevalue("postgres_url")
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(text(f"TRUNCATE {TABLES} RESTART IDENTITY CASCADE"))
    engine.dispose()
    return url


@pytest.fixture
def settings(database_url: str) -> Settings:
    return Settings(database_url=database_url)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    """The real app in process, on the test's own database."""
    with TestClient(create_app(settings)) as test_client:
        yield test_client


@pytest.fixture
def store(tmp_path) -> Iterator[PriorClient]:
    """The SDK on the real app in process, on a fresh SQLite file: for learner-side tests."""
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'store.sqlite'}", access_log=False)
    with TestClient(create_app(settings)) as http:
        yield PriorClient(http_client=http)


@pytest.fixture
def engine(client: TestClient):  # type: ignore[no-untyped-def]
    """The app's own engine, for checks that look under the API."""
    return client.app.state.engine  # type: ignore[attr-defined]
