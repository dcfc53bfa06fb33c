"""A decayed look-up of a domain without a half-life: the first replays the whole ledger and
starts the domain's key index, which later look-ups fill in a batch at a time; once it is
complete, a look-up of a few keys decodes only the deltas that touched them (inline, on
SQLite). Contributions written while it fills are indexed by their writers. The answers are
the whole replay's (the decayed snapshot's), to the bit, at every step."""

import sqlite3

from fastapi.testclient import TestClient
from sqlalchemy import text

from priorstore.app import create_app
from priorstore.reads import key_index
from priorstore.settings import Settings

ACTIONS = ["N", "S", "E", "W"]
WANTED = ["k2", "k3", "k9", "late", "nowhere"]


def submit(http, number, keys):
    q = [[1.0 if a == (number + j) % 4 else 0.0 for a in range(4)] for j in range(len(keys))]
    made = http.post(
        "/v1/domains/flat/q-functions", json={"observations": keys, "q": q, "weight": 1.0 + number}
    )
    assert made.status_code == 201, made.text
    return made.json()["id"]


def fill_flat(http):
    """Domain `flat` (no half-life): 12 contributions of 2 keys each, the fourth retracted."""
    body = {"name": "flat", "actions": ACTIONS, "pseudocount": 1.0}
    assert http.post("/v1/domains", json=body).status_code == 201
    ids = [submit(http, number, [f"k{number}", f"k{number + 1}"]) for number in range(12)]
    assert http.delete(f"/v1/domains/flat/contributions/{ids[3]}").status_code == 200


def keys_pending(http):
    with http.app.state.engine.connect() as conn:
        return conn.execute(text("SELECT keys_pending FROM domains WHERE name = 'flat'")).scalar()


def assert_the_whole_replays(http, params):
    snapshot = http.get("/v1/domains/flat/snapshot", params=params).json()
    body = http.get("/v1/domains/flat/priors", params={**params, "obs": WANTED, "mode": "alpha"}).json()
    whole = dict(zip(snapshot["observations"], snapshot["alpha"], strict=True))
    assert body["half_life"] == params["half_life"]
    assert body["known"] == [key in whole for key in WANTED]
    assert body["priors"] == [whole.get(key, [1.0] * 4) for key in WANTED]
    effective = dict(zip(snapshot["observations"], snapshot["effective_counts"], strict=True))
    assert body["effective_counts"] == [effective.get(key, 0.0) for key in WANTED]


def test_look_ups_fill_the_index_a_batch_each_and_writes_meanwhile_index_themselves(
    uncached_store, monkeypatch
):
    monkeypatch.setattr(key_index, "BATCH", 3)
    monkeypatch.setattr(key_index, "MOST_BATCHES", 1)
    fill_flat(uncached_store)
    assert keys_pending(uncached_store) is None
    seen = []
    for number in range(12, 18):
        assert_the_whole_replays(uncached_store, {"half_life": 3.0})
        seen.append(keys_pending(uncached_store))
        submit(uncached_store, number, ["late", "k2"] if number % 2 else ["late"])  # written while it fills
    # 12 contributions, newest first, 3 a look-up: ids 10-12, 7-9, 4-6, then 1-3 and done.
    assert seen[:4] == [9, 6, 3, 0] and seen[4:] == [0, 0]
    for params in ({"half_life": 3.0}, {"half_life": 0.5, "as_of": 15}, {"half_life": 8.0, "as_of": 6}):
        assert_the_whole_replays(uncached_store, params)


def test_a_complete_index_answers_look_ups_of_few_deltas_inline(uncached_store, lane_runs, database_url):
    fill_flat(uncached_store)
    assert_the_whole_replays(uncached_store, {"half_life": 2.0})  # replayed in the lane; indexes all 12
    assert keys_pending(uncached_store) == 0
    assert [key[0] for key in lane_runs if key[0] == "past"] == ["past"]
    lane_runs.clear()
    submit(uncached_store, 12, ["late"])
    assert_the_whole_replays(uncached_store, {"half_life": 2.0})
    # PostgreSQL's look-ups take the pool, not the event loop: they keep the lane.
    looked_up = [key for key in lane_runs if key[0] == "past"]
    assert len(looked_up) == (0 if database_url.startswith("sqlite") else 1)


def test_reads_that_do_not_decay_a_few_keys_never_start_it(uncached_store):
    fill_flat(uncached_store)
    for params in ({}, {"as_of": 5}, {"half_life": "inf"}):
        assert (
            uncached_store.get("/v1/domains/flat/priors", params={**params, "obs": WANTED}).status_code == 200
        )
    assert uncached_store.get("/v1/domains/flat/snapshot", params={"half_life": 2.0}).status_code == 200
    assert keys_pending(uncached_store) is None


def test_an_import_merged_into_an_indexed_domain_indexes_its_contributions(uncached_store, tmp_path):
    fill_flat(uncached_store)
    assert_the_whole_replays(uncached_store, {"half_life": 2.0})
    assert keys_pending(uncached_store) == 0
    url = f"sqlite:///{tmp_path / 'other.sqlite'}"
    with TestClient(create_app(Settings(database_url=url))) as other:
        fill_flat(other)  # the same keys, other contributions (other uids)
        submit(other, 12, ["late", "k9"])
        export = other.get("/v1/domains/flat/export").content
    merged = uncached_store.post("/v1/import", content=export, headers={"Content-Type": "application/json"})
    assert merged.status_code in (200, 201), merged.text
    assert keys_pending(uncached_store) == 0
    assert_the_whole_replays(uncached_store, {"half_life": 2.0})


def test_a_batch_is_bounded_by_its_cells_one_contribution_at_least(uncached_store, monkeypatch):
    monkeypatch.setattr(key_index, "BATCH_CELLS", 3)  # each contribution has 2 cells
    monkeypatch.setattr(key_index, "MOST_BATCHES", 1)
    fill_flat(uncached_store)
    seen = []
    for _ in range(3):
        assert_the_whole_replays(uncached_store, {"half_life": 3.0})
        seen.append(keys_pending(uncached_store))
    assert seen == [11, 10, 9]


def test_an_index_that_cannot_be_written_leaves_the_answer_alone(tmp_path):
    """SQLite's writer lock held by another connection past the busy timeout: the look-up
    answers, and a later one indexes."""
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    settings = Settings(database_url=url, snapshot_cache_bytes=0, sqlite_busy_timeout_ms=50)
    with TestClient(create_app(settings)) as http:
        fill_flat(http)
        holder = sqlite3.connect(tmp_path / "store.sqlite", isolation_level=None)
        holder.execute("BEGIN IMMEDIATE")
        try:
            assert_the_whole_replays(http, {"half_life": 3.0})
            assert keys_pending(http) is None
        finally:
            holder.execute("ROLLBACK")
            holder.close()
        assert_the_whole_replays(http, {"half_life": 3.0})
        assert keys_pending(http) == 0
