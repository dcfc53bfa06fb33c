"""Reads from a real PostgreSQL streaming replica (`READ_DATABASE_URL`): prior, snapshot and
history reads go to the replica, read-your-writes holds through `min_version`, and a lagging
(replay paused) or stopped replica never answers older than asked nor fails a read.

Which database answered shows in the answer's version: with the replica's replay paused, a
write lands on the primary only, so a read that still says the old version came from the
replica, and one that says the new version came from the primary.
"""

import asyncio
import os
import time
from collections.abc import Iterator

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from actionpriors.client import AsyncPriorClient, PriorClient
from priorstore.app import create_app
from priorstore.ops import about
from priorstore.settings import Settings

from ..replica_support import Standby
from ..support import PRIORSTORE, free_port, new_postgres_database, running_process

pytestmark = pytest.mark.replica

Q = [[1.0, 0.0, 0.0]]


@pytest.fixture(scope="module")
def standby() -> Iterator[Standby]:
    with Standby.create() as made:
        yield made


@pytest.fixture(scope="module")
def primary_url(standby: Standby) -> Iterator[str]:
    with new_postgres_database() as url:
        yield url


@pytest.fixture
def routed(primary_url: str, standby: Standby) -> Iterator[TestClient]:
    """The app with the standby as its one replica, a domain `maze` at version 1 replayed."""
    engine = create_engine(primary_url)
    with engine.begin() as conn:
        tables = "api_keys, counts, decay_keys, contributions, domains"
        conn.execute(text(f"TRUNCATE {tables} RESTART IDENTITY CASCADE"))
    engine.dispose()
    settings = Settings(
        database_url=primary_url,
        read_database_url=standby.url(primary_url),
        replica_down_seconds=0.5,
        checkpoint_every=2,
        access_log=False,
    )
    with TestClient(create_app(settings)) as http:
        assert http.post("/v1/domains", json={"name": "maze", "actions": list("abc")}).status_code == 201
        submit(http, "one")
        standby.wait_caught_up()
        yield http


@pytest.fixture
def paused(standby: Standby) -> Iterator[Standby]:
    standby.pause_replay()
    try:
        yield standby
    finally:
        standby.resume_replay()


def submit(http: TestClient | httpx.Client, key: str) -> int:
    answer = http.post("/v1/domains/maze/q-functions", json={"observations": [key], "q": Q})
    assert answer.status_code == 201, answer.text
    return answer.json()["version"]


def version_read(http: TestClient, **params: object) -> int:
    answer = http.get("/v1/domains/maze/priors", params={"obs": "one", **params})
    assert answer.status_code == 200, answer.text
    return answer.json()["version"]


def test_a_write_answers_its_version_and_min_version_reads_it_past_a_lagging_replica(routed, paused):
    written = submit(routed, "two")
    assert written == 2
    assert version_read(routed) == 1  # the replica answered: it has not replayed the write
    assert version_read(routed, min_version=written) == 2  # it is behind min_version: the primary
    query = routed.post(
        "/v1/domains/maze/priors/query", params={"min_version": written}, json={"observations": ["two"]}
    )
    assert query.json()["version"] == 2 and query.json()["known"] == [True]
    snapshot = routed.get("/v1/domains/maze/snapshot", params={"min_version": written})
    assert snapshot.json()["version"] == 2 and "two" in snapshot.json()["observations"]
    # As of a version the replica has not reached: the primary answers, not the replica's 422.
    past = routed.get("/v1/domains/maze/priors", params={"obs": "two", "as_of": 2})
    assert past.status_code == 200 and past.json()["known"] == [True]
    paused.resume_replay()
    paused.wait_caught_up()
    assert version_read(routed) == 2


def test_a_replica_never_hands_a_caller_an_older_snapshot_than_its_copy(routed, paused):
    old = routed.get("/v1/domains/maze/snapshot")  # from the replica, now in the cache too
    submit(routed, "two")
    new = routed.get("/v1/domains/maze/snapshot", params={"min_version": 2})
    assert new.json()["version"] == 2 and new.headers["etag"] != old.headers["etag"]
    # Revalidating the new copy: the replica (still at version 1) does not answer with version 1.
    again = routed.get("/v1/domains/maze/snapshot", headers={"If-None-Match": new.headers["etag"]})
    assert again.status_code == 304 and again.headers["etag"] == new.headers["etag"]
    # The old copy, revalidated without min_version, is the replica's own version: still current there.
    assert (
        routed.get("/v1/domains/maze/snapshot", headers={"If-None-Match": old.headers["etag"]}).status_code
        == 304
    )
    # The cache keeps each body under its own version's tag: the old body never answers for the new.
    assert routed.get("/v1/domains/maze/snapshot", params={"min_version": 2}).content == new.content


def test_min_version_beyond_the_primary_is_a_409_and_changes_nothing(routed):
    for answer in (
        routed.get("/v1/domains/maze/priors", params={"obs": "one", "min_version": 5}),
        routed.get("/v1/domains/maze/snapshot", params={"min_version": 5}),
        routed.post("/v1/domains/maze/priors/query", params={"min_version": 5}, json={"observations": ["a"]}),
    ):
        assert answer.status_code == 409, answer.text
        error = answer.json()["error"]
        assert error["type"] == "version_not_reached"
        assert error["details"] == {"min_version": 5, "version": 1}
    assert version_read(routed, min_version=1) == 1


def test_history_reads_on_the_replica_store_their_checkpoints_through_the_primary(routed, standby):
    for key in ("two", "three", "four"):
        submit(routed, key)
    standby.wait_caught_up()
    past = routed.get("/v1/domains/maze/priors", params={"obs": ["two", "four"], "as_of": 3})
    assert past.status_code == 200 and past.json()["known"] == [True, False]
    engines = routed.app.state.read_engines  # type: ignore[attr-defined]
    assert engines.in_turn() == engines.replicas  # the replica answered, and was not marked down
    with engines.primary.connect() as conn:
        stored = conn.execute(text("SELECT version FROM checkpoints ORDER BY version")).scalars().all()
    assert stored == [2]  # checkpoint_every=2: built from the replica's ledger, kept by the primary


def test_a_decayed_look_up_on_the_replica_indexes_the_keys_through_the_primary(routed, standby):
    for key in ("two", "one"):
        submit(routed, key)
    standby.wait_caught_up()
    params = {"obs": ["one", "two"], "half_life": 2, "mode": "alpha"}
    replayed = routed.get("/v1/domains/maze/priors", params=params)
    assert replayed.status_code == 200, replayed.text
    engines = routed.app.state.read_engines  # type: ignore[attr-defined]
    assert engines.in_turn() == engines.replicas  # the replica answered, and was not marked down
    with engines.primary.connect() as conn:
        assert conn.execute(text("SELECT keys_pending FROM domains")).scalar() == 0
        indexed = conn.execute(text("SELECT count(*) FROM decay_keys")).scalar()
    assert indexed == 3  # "one" by two contributions, "two" by one
    standby.wait_caught_up()
    indexed_read = routed.get("/v1/domains/maze/priors", params=params)  # the replica's index
    assert indexed_read.json()["priors"] == replayed.json()["priors"]
    assert indexed_read.json()["effective_counts"] == replayed.json()["effective_counts"]


def test_a_stopped_replica_fails_no_read_and_is_used_again_once_back(routed, standby):
    engines = routed.app.state.read_engines  # type: ignore[attr-defined]
    standby.stop()
    try:
        for _ in range(5):  # mid-run: the pooled connections to it are broken
            assert version_read(routed) == 1
        snapshot = routed.get("/v1/domains/maze/snapshot")
        assert snapshot.status_code == 200 and snapshot.json()["version"] == 1
        submit(routed, "two")
        assert version_read(routed, min_version=2) == 2
    finally:
        standby.start()
    standby.wait_caught_up()
    standby.pause_replay()
    try:
        submit(routed, "three")
        time.sleep(engines.down_seconds)
        assert version_read(routed) == 2  # back in the turn: the (paused) replica answered
    finally:
        standby.resume_replay()


def test_the_sdks_read_their_own_writes_through_a_lagging_replica_over_http(primary_url, standby, paused):
    """`priorstore serve` with READ_DATABASE_URL, the blocking and the asyncio client."""
    port = free_port()
    command = [str(PRIORSTORE), "serve", "--port", str(port), "--database-url", primary_url]
    env = {**os.environ, "READ_DATABASE_URL": standby.url(primary_url), "ACCESS_LOG": "false"}
    with running_process(command, f"http://127.0.0.1:{port}", env=env) as base_url:
        with PriorClient(base_url=base_url) as sdk:
            # Where reads go is stated, without the password a URL may carry.
            assert sdk.info().read_replicas == [about.database_label(standby.url(primary_url))]
            sdk.ensure_domain("sdk", list("abc"))
            written = sdk.submit_q_function("sdk", [[0.0, 2.0, 0.0]], ["seen"])[0]
            assert sdk.priors("sdk", ["seen"]).known.tolist() == [True]
            snapshot = sdk.snapshot("sdk")
            assert snapshot is not None and snapshot["version"] == written.version

        async def async_twin() -> None:
            async with AsyncPriorClient(base_url=base_url) as client:
                contribution = (await client.submit_q_function("sdk", [[0.0, 0.0, 3.0]], ["later"]))[0]
                priors = await client.priors("sdk", ["later"])
                assert priors.version == contribution.version and priors.known.tolist() == [True]

        asyncio.run(async_twin())
        # A reader that wrote nothing asks for nothing; the replica has not seen the domain at
        # all (it was created while replay was paused): its 404 is left to the primary.
        with httpx.Client(base_url=base_url) as plain:
            answer = plain.get("/v1/domains/sdk/priors", params={"obs": "seen"})
            assert answer.status_code == 200 and answer.json()["known"] == [True]
