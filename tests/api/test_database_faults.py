"""A read that fails in the database answers 503 (retry later), not 500, and costs its
connection: the next read takes a fresh one.

The reads that run on the driver's own cursor (the inline look-ups and the pooled ones)
used to let the driver's errors escape unwrapped, as a 500. SQLite's progress handler
makes a real connection abort its statements with SQLITE_INTERRUPT, the same
OperationalError a database that went away raises.

A SQLite connection that went read-only is replaced, not kept: writes recover on their own.
`PRAGMA query_only` makes a real pooled connection answer writes with SQLITE_READONLY, as one
opened while the store's folder was read-only does once the folder is writable again.

Engines opening a new store file at once all get a connection: the first to put it in WAL
mode wins, and the others wait for that instead of failing with "database is locked".
"""

import sqlite3
import threading
from pathlib import Path

import httpx
from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.settings import Settings
from priorstore.store.db import make_engine, read_transaction

PRIORS = "/v1/domains/maze/priors?obs=a"
QUERY = "/v1/domains/maze/priors/query"
Q = "/v1/domains/maze/q-functions"
MANY = {"observations": [f"k{i}" for i in range(500)]}  # past the inline look-ups: the pool's


def _interrupt(dbapi_connection: object) -> None:
    dbapi_connection.set_progress_handler(lambda: 1, 1)  # type: ignore[attr-defined]


def _store(tmp_path: Path) -> TestClient:
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'store.sqlite'}", access_log=False)
    return TestClient(create_app(settings))


def _unavailable(response: httpx.Response) -> bool:
    return response.status_code == 503 and response.json()["error"]["type"] == "unavailable"


def test_an_inline_read_that_fails_answers_503_then_recovers(tmp_path: Path) -> None:
    from priorstore.reads import inline_reads

    with _store(tmp_path) as http:
        assert http.post("/v1/domains", json={"name": "maze", "actions": list("NSEW")}).status_code == 201
        assert http.get(PRIORS).status_code == 200  # the loop now holds its connection
        engine = http.app.state.engine  # type: ignore[attr-defined]
        _interrupt(inline_reads._held[engine].driver_connection)
        failed = http.get(PRIORS)
        assert _unavailable(failed) and failed.headers["retry-after"] == "1"
        assert http.get(PRIORS).status_code == 200


def test_a_pooled_read_that_fails_answers_503_then_recovers(tmp_path: Path) -> None:
    with _store(tmp_path) as http:
        assert http.post("/v1/domains", json={"name": "maze", "actions": list("NSEW")}).status_code == 201
        engine = http.app.state.engine  # type: ignore[attr-defined]
        engine.dispose()
        pooled = engine.raw_connection()  # the pool's only connection from now on
        _interrupt(pooled.driver_connection)
        pooled.close()
        assert _unavailable(http.post(QUERY, json=MANY))
        recovered = http.post(QUERY, json=MANY)
        assert recovered.status_code == 200 and len(recovered.json()["priors"]) == 500


def test_a_connection_that_turned_read_only_is_discarded(tmp_path: Path) -> None:
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'store.sqlite'}", access_log=False)
    with TestClient(create_app(settings)) as http:
        assert http.post("/v1/domains", json={"name": "maze", "actions": list("NSEW")}).status_code == 201
        engine = http.app.state.engine  # type: ignore[attr-defined]
        engine.dispose()
        with engine.connect() as conn:  # the pool's only connection from now on
            conn.exec_driver_sql("PRAGMA query_only=ON")
            conn.commit()
        first = http.post(Q, json={"observations": ["a"], "q": [[1, 0, 0, 0]]})
        assert first.status_code == 503 and first.json()["error"]["type"] == "unavailable"
        statuses = [
            http.post(Q, json={"observations": [f"k{i}"], "q": [[1, 0, 0, 0]]}).status_code for i in range(10)
        ]
        assert statuses == [201] * 10
        assert http.get("/readyz").status_code == 200
        assert http.get("/v1/domains/maze").json()["version"] == 10


def _open_and_read(path: Path, start: threading.Barrier, failures: list[BaseException]) -> None:
    engine = make_engine(f"sqlite:///{path}")
    start.wait()
    try:
        with read_transaction(engine) as conn:
            conn.exec_driver_sql("SELECT count(*) FROM t")
    except BaseException as exc:
        failures.append(exc)
    finally:
        engine.dispose()


def test_engines_opening_a_new_store_at_once_all_connect(tmp_path: Path) -> None:
    """The dashboard's keeper opened its engine beside the app's pool as a fresh store
    started, and one of them failed to switch the file to WAL (about 1 start in 15)."""
    for trial in range(40):
        path = tmp_path / f"store{trial}.sqlite"
        with sqlite3.connect(path) as made:  # as migrations leave it: a rollback journal
            made.execute("CREATE TABLE t (x INTEGER)")
        start, failures = threading.Barrier(3), list[BaseException]()
        threads = [threading.Thread(target=_open_and_read, args=(path, start, failures)) for _ in range(3)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        assert failures == []
        with sqlite3.connect(path) as check:
            assert check.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
