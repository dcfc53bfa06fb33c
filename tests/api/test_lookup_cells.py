"""A big look-up of the counts table (`counts.counts_for_keys`): every cell back in its place
across many chunks of rows, and without setting off the garbage collector."""

import gc

import numpy as np
import pytest
from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.settings import Settings
from priorstore.store import counts
from priorstore.store.db import dbapi_read, is_sqlite

ACTIONS = ["N", "S", "E", "W"]
N_KEYS = 10 * counts.ROW_CHUNK + 7  # rows span many chunks, the last one short


def big_domain(http: TestClient) -> tuple[list[str], np.ndarray]:
    """N_KEYS keys: key i has a count for action i % 4, and for action (i + 1) % 4 when i is
    even (a tie: the count splits); the keys and their expected counts."""
    assert http.post("/v1/domains", json={"name": "big", "actions": ACTIONS}).status_code == 201
    keys = [f"k{i}" for i in range(N_KEYS)]
    q = np.zeros((N_KEYS, 4))
    q[np.arange(N_KEYS), np.arange(N_KEYS) % 4] = 1.0
    even = np.arange(0, N_KEYS, 2)
    q[even, (even + 1) % 4] = 1.0
    response = http.post("/v1/domains/big/q-functions", json={"observations": keys, "q": q.tolist()})
    assert response.status_code == 201, response.text
    return keys, q / q.sum(axis=1, keepdims=True)


@pytest.fixture
def stored(client, engine):
    return engine, *big_domain(client)


@pytest.fixture
def sqlite_stored(tmp_path):
    """`stored` on SQLite only: its statement is the one whose rows come in chunks."""
    with TestClient(create_app(Settings(database_url=f"sqlite:///{tmp_path / 'store.sqlite'}"))) as http:
        yield http.app.state.engine, *big_domain(http)  # type: ignore[attr-defined]


def domain_id(engine) -> int:
    with dbapi_read(engine) as cursor:
        cursor.execute("SELECT id FROM domains WHERE name = 'big'")
        return int(cursor.fetchone()[0])


def test_every_cell_comes_back_in_place_with_unknown_and_repeated_keys(stored):
    engine, keys, expected = stored
    asked = ["unseen", *reversed(keys), keys[5], "also unseen", keys[0]]
    with dbapi_read(engine) as cursor:
        matrix, known = counts.counts_for_keys(cursor, is_sqlite(engine), domain_id(engine), asked, 4)
    want = np.vstack([np.zeros(4), expected[::-1], expected[5], np.zeros(4), expected[0]])
    np.testing.assert_array_equal(matrix, want)
    np.testing.assert_array_equal(known, [False, *[True] * N_KEYS, True, False, True])


def test_no_key_stored_gives_zeros(stored):
    engine, _, _ = stored
    with dbapi_read(engine) as cursor:
        matrix, known = counts.counts_for_keys(cursor, is_sqlite(engine), domain_id(engine), ["a", "b"], 4)
    np.testing.assert_array_equal(matrix, np.zeros((2, 4)))
    assert not known.any()


def test_a_big_look_up_sets_off_no_garbage_collection(sqlite_stored):
    """Row tuples piling up (one per cell) set off a young pass every 700, and, in a server,
    now and then a full one over all its long-lived objects."""
    engine, keys, _ = sqlite_stored
    passes = []

    def count(phase: str, info: dict) -> None:
        if phase == "start":
            passes.append(info["generation"])

    identifier = domain_id(engine)
    gc.collect()
    gc.callbacks.append(count)
    try:
        with dbapi_read(engine) as cursor:
            counts.counts_for_keys(cursor, True, identifier, keys, 4)
    finally:
        gc.callbacks.remove(count)
    # ~7,500 rows: 10 young passes if they were all kept at once; a stray one may come from
    # whatever else the process allocates meanwhile.
    assert len(passes) <= 1, passes
