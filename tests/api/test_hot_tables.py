"""Look-ups of many keys from a domain's counts table kept in memory: the second such look-up
at one version loads it in the background, later ones at that version read it, and the
answers are the database's, to the bit, before and after, across writes and retractions."""

import dataclasses
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.reads import hot_tables
from priorstore.settings import Settings
from priorstore.store import domains

from ..support import new_postgres_database

ACTIONS = ["N", "S", "E", "W"]
KEYS = [f"k{i:04d}" for i in range(1000)]
ASKED = [*KEYS[::3], "nowhere", "k9999"]  # 334 known keys and two never seen


def store(database_url, **settings):
    return TestClient(create_app(Settings(database_url=database_url, **settings)))


def submit(http, keys, seed, name="big"):
    q = np.random.default_rng(seed).normal(size=(len(keys), len(ACTIONS))).tolist()
    made = http.post(f"/v1/domains/{name}/q-functions", json={"observations": keys, "q": q, "weight": 0.7})
    assert made.status_code == 201, made.text
    return made.json()["id"]


def query(http, name="big"):
    body = {"observations": ASKED, "mode": "alpha"}
    answer = http.post(f"/v1/domains/{name}/priors/query", json=body)
    assert answer.status_code == 200, answer.text
    return answer.json()


def kept_version(http, name="big"):
    with http.app.state.engine.connect() as conn:
        record = domains.find(conn, name)
    return http.app.state.hot_tables.version_kept(record)


def wait_kept(http, version, name="big"):
    deadline = time.monotonic() + 10
    while kept_version(http, name) != version:
        assert time.monotonic() < deadline, "the table was not loaded"
        time.sleep(0.02)


@pytest.fixture
def http(database_url):
    with store(database_url) as client:
        assert client.post("/v1/domains", json={"name": "big", "actions": ACTIONS}).status_code == 201
        yield client


def test_the_second_look_up_at_a_version_loads_the_table_and_the_answers_stay_the_databases(http):
    submit(http, KEYS, 0)
    submit(http, KEYS[:500], 1)
    first = query(http)  # the database's answer; no table yet
    assert kept_version(http) is None
    assert query(http) == first  # a second miss at version 2: loading
    wait_kept(http, 2)
    assert query(http) == first  # from the table
    assert first["known"] == [True] * 334 + [False, False]


def test_after_writes_and_retractions_the_first_look_up_moves_the_table_forward_to_the_bit(
    http, database_url
):
    """Each look-up at a new version replays the writes since onto the kept table at once (no
    load); its answers are those of a store that keeps no tables, i.e. the database's."""
    made = [submit(http, KEYS, 0)]
    query(http)
    query(http)
    wait_kept(http, 1)
    rng = np.random.default_rng(5)
    with store(database_url, hot_table_bytes=0) as database:
        for step in range(12):
            if step % 4 == 3:  # a retraction of an earlier write, keys it alone held included
                gone = made.pop(int(rng.integers(len(made))))
                assert http.delete(f"/v1/domains/big/contributions/{gone}").status_code == 200
            else:
                start = int(rng.integers(0, 900))
                made.append(submit(http, [*KEYS[start : start + 150], f"new{step}"], 10 + step))
            moved = query(http)
            assert kept_version(http) == moved["version"]  # moved forward, not loaded
            assert moved == query(database)
        first = made[0]
        assert http.delete(f"/v1/domains/big/contributions/{first}").status_code == 200
        retracted = query(http)
        assert retracted == query(database)
    assert retracted["known"].count(False) > 2  # keys only the first write held are gone


def test_a_read_behind_the_kept_table_reads_the_database_and_keeps_the_table(http):
    """A replica behind the primary reads an older version than the table kept: that look-up
    is the replica's own (None here: the caller reads its database), and the newer table
    stays kept, neither reloaded nor replaced, for the reads that are at its version."""
    submit(http, KEYS, 0)
    submit(http, KEYS[:500], 1)
    query(http)
    query(http)
    wait_kept(http, 2)
    tables = http.app.state.hot_tables
    with http.app.state.engine.connect() as conn:
        now = domains.find(conn, "big")
    behind = dataclasses.replace(now, version=1)
    for _ in range(3):  # a second miss at one version would load a table, were none kept
        assert tables.look_up(http.app.state.engine, None, behind, ASKED) is None
    assert kept_version(http) == 2 and not tables._loading
    assert tables.look_up(http.app.state.engine, None, now, ASKED) is not None


def test_writes_an_import_adds_are_not_replayed_the_next_version_is_loaded(http, database_url):
    """An import sums its batches before it adds them to the counts: a look-up after one reads
    the database and has that version loaded, so the table never drifts from it by rounding."""
    submit(http, KEYS, 0)
    query(http)
    query(http)
    wait_kept(http, 1)
    with store(database_url) as source:
        assert source.post("/v1/domains", json={"name": "other", "actions": ACTIONS}).status_code == 201
        for seed in range(3):
            submit(source, KEYS[seed * 100 : seed * 100 + 400], 20 + seed, name="other")
        exported = source.get("/v1/domains/other/export").json()
    exported["domain"]["name"] = "big"
    imported = http.post("/v1/import", json=exported)
    assert imported.status_code == 200, imported.text
    after = query(http)
    assert after["version"] == 4
    wait_kept(http, 4)
    assert query(http) == after
    with store(database_url, hot_table_bytes=0) as database:
        assert query(database) == after


def test_a_few_keys_and_a_decaying_domains_own_reads_never_load_one(http):
    submit(http, KEYS, 0)
    for _ in range(3):
        few = http.get("/v1/domains/big/priors", params={"obs": KEYS[:5]})
        assert few.status_code == 200
    assert (
        http.post("/v1/domains", json={"name": "fade", "actions": ACTIONS, "half_life": 4}).status_code == 201
    )
    submit(http, KEYS, 0, name="fade")
    for _ in range(3):
        query(http, "fade")
    time.sleep(0.2)
    assert kept_version(http) is None and kept_version(http, "fade") is None


def test_a_table_over_the_bound_is_not_kept_nor_loaded_again(database_url, monkeypatch):
    loads = []
    load = hot_tables.HotTables._load
    monkeypatch.setattr(hot_tables.HotTables, "_load", lambda self, *args: loads.append(load(self, *args)))
    with store(database_url, hot_table_bytes=1024) as http:
        assert http.post("/v1/domains", json={"name": "big", "actions": ACTIONS}).status_code == 201
        submit(http, KEYS, 0)
        answers = [query(http) for _ in range(2)]
        deadline = time.monotonic() + 10
        while not loads:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        answers += [query(http) for _ in range(3)]
        time.sleep(0.2)
        assert len(loads) == 1 and kept_version(http) is None
        assert all(answer == answers[0] for answer in answers)


def test_a_postgresql_collation_that_is_not_code_point_order_gives_the_same_answers():
    """en-US orders "a A a-c ab B": the table (and the snapshot) come back in code-point order,
    so a search of them finds every key the database has."""
    mixed = sorted({*KEYS, "a", "A", "a-c", "ab", "B", "Zed", "zed", "é"})
    icu = "TEMPLATE template0 LOCALE_PROVIDER icu ICU_LOCALE 'en-US'"
    with new_postgres_database(options=icu) as url, store(url) as http:
        assert http.post("/v1/domains", json={"name": "big", "actions": ACTIONS}).status_code == 201
        submit(http, mixed, 0)
        snapshot = http.get("/v1/domains/big/snapshot").json()
        assert snapshot["observations"] == mixed  # code-point order: "A" < "B" < "Zed" < "a"
        body = {"observations": [*mixed, "nowhere"], "mode": "alpha"}
        answers = [http.post("/v1/domains/big/priors/query", json=body).json() for _ in range(2)]
        wait_kept(http, 1)
        answers.append(http.post("/v1/domains/big/priors/query", json=body).json())
        assert all(answer == answers[0] for answer in answers)
        assert answers[0]["known"] == [True] * len(mixed) + [False]
        alpha = dict(zip(snapshot["observations"], snapshot["alpha"], strict=True))
        assert answers[0]["priors"][: len(mixed)] == [alpha[key] for key in mixed]
