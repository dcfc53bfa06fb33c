"""Deleting a domain while writers submit to it leaves no count behind (counts have no
foreign key: the domain row's lock is what guarantees this)."""

import threading

import httpx
import pytest
from sqlalchemy import create_engine, text

from ..support import new_postgres_database, running_server

ORPHANS = "SELECT count(*) FROM counts WHERE domain_id NOT IN (SELECT id FROM domains)"


BODY = {"observations": [f"o{i}" for i in range(200)], "q": [[1.0, 0.0]] * 200}


def _write_until(base_url: str, stop: threading.Event, statuses: list[int]) -> None:
    with httpx.Client(base_url=base_url, timeout=30) as writer:
        while not stop.is_set():
            statuses.append(writer.post("/v1/domains/doomed/q-functions", json=BODY).status_code)


def _race(base_url: str, rounds: int) -> list[int]:
    """Each round: create the domain, start writers, delete it under them."""
    statuses: list[int] = []
    with httpx.Client(base_url=base_url, timeout=30) as http:
        for _ in range(rounds):
            http.post("/v1/domains", json={"name": "doomed", "actions": ["a", "b"], "pseudocount": 1.0})
            stop = threading.Event()
            start = len(statuses)
            writers = [threading.Thread(target=_write_until, args=(base_url, stop, statuses)) for _ in "abc"]
            for thread in writers:
                thread.start()
            while 201 not in statuses[start:]:  # the writers are in full flow before the delete
                stop.wait(0.01)
            assert http.delete("/v1/domains/doomed").status_code == 204
            stop.set()
            for thread in writers:
                thread.join()
    return statuses


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_no_count_outlives_its_domain(tmp_path, backend):
    def check(url: str) -> None:
        with running_server(url, "--workers", "2") as base_url:
            statuses = _race(base_url, rounds=5)
        assert set(statuses) <= {201, 404} and 404 in statuses
        engine = create_engine(url)
        with engine.connect() as conn:
            assert conn.execute(text(ORPHANS)).scalar_one() == 0
            assert conn.execute(text("SELECT count(*) FROM counts")).scalar_one() == 0
        engine.dispose()

    if backend == "sqlite":
        check(f"sqlite:///{tmp_path / 'store.sqlite'}")
    else:
        with new_postgres_database() as url:
            check(url)
