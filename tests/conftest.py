"""Shared fixtures: every API test runs on a fresh SQLite file and on the local PostgreSQL."""

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from actionpriors.client import PriorClient
from priorstore.app import create_app
from priorstore.settings import Settings

from .pg_ready import PG_SKIPPED, unreachable
from .support import new_postgres_database

TABLES = "api_keys, counts, decay_keys, contributions, domains"
#: Tests that time a server against the wall clock (a request's latency under a slow body, how
#: long a shutdown takes, probes' p99 under a burst) or measure its memory: `make test` runs
#: them alone, after the parallel run, not beside it. A file, or one test function of a file.
SERIAL = (
    "tests/system/test_shutdown.py",
    "tests/system/test_history_lane.py",
    "tests/system/test_key_memory.py",
    *(
        f"tests/system/test_limits.py::{name}"  # the real server that refuses before it reads
        for name in (
            "test_a_body_without_a_key_is_401_before_a_byte_of_it_is_sent",
            "test_a_body_declared_past_the_limit_is_413_before_it_is_sent",
            "test_healthz_answers_within_100_ms_while_a_128_mib_body_without_a_key_is_sent",
            "test_a_streamed_body_past_the_limit_is_cut_off_without_being_kept",
            "test_an_over_long_url_is_414_in_the_error_shape",
            "test_oversized_headers_are_431_in_the_error_shape",
            "test_a_client_that_stops_sending_its_body_gets_408",
            "test_a_body_trickled_in_a_byte_at_a_time_is_cut_off_at_the_total_bound",
            "test_a_request_head_that_does_not_arrive_in_time_gets_408",
            "test_a_head_without_end_is_cut_off_with_431",
        )
    ),
)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "serial: run alone, not beside other pytest-xdist workers")
    config.addinivalue_line("markers", "replica: starts a PostgreSQL standby of its own (never skipped)")
    message = unreachable()
    if message:
        raise pytest.UsageError(message)


def runs_alone(nodeid: str) -> bool:
    """Whether a test is in SERIAL: its file is, or its function (any of its parameters)."""
    test = nodeid.split("[", 1)[0]
    return any(test == entry or test.startswith(f"{entry}::") for entry in SERIAL)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if runs_alone(item.nodeid):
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


@pytest.fixture
def sqlite_store(tmp_path: Path) -> tuple[Path, str]:
    """A live SQLite store with one domain and two contributions (its -wal file exists), for
    the CLI to work on: its path and its URL."""
    path = tmp_path / "store.sqlite"
    url = f"sqlite:///{path}"
    with TestClient(create_app(Settings(database_url=url, access_log=False))) as http:
        http.post("/v1/domains", json={"name": "maze", "actions": list("NSEW")})
        for key in ("a", "b"):
            http.post("/v1/domains/maze/q-functions", json={"observations": [key], "q": [[1, 0, 0, 0]]})
    return path, url
