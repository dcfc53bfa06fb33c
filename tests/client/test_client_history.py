"""The SDK's side of the ledger's history: tags on both submits, priors and snapshots as of a
version or without some contributions, and a RemotePrior pinned to a version."""

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from actionpriors.client import AsyncPriorClient, PriorClient
from actionpriors.errors import UnprocessableEntityError
from actionpriors.remote import RemotePrior

ACTIONS = ["N", "S", "E", "W"]
NORTH, EAST = [1.0, 0, 0, 0], [0, 0, 1.0, 0]


@pytest.fixture
def http(client: TestClient) -> TestClient:
    """The real app, on SQLite and on PostgreSQL."""
    return client


@pytest.fixture
def store(http: TestClient) -> PriorClient:
    """Task 1 says N at "a" (v1), task 2 says E at "a" (v2), a trajectory of task 3 (v3)."""
    client = PriorClient(http_client=http)
    client.create_domain("maze", ACTIONS, pseudocount=1.0)
    client.submit_q_function("maze", np.array([NORTH]), ["a"], tags={"task": "1", "run": "r"})
    client.submit_q_function("maze", np.array([EAST]), ["a"], tags={"task": "2", "run": "r"}, format="json")
    client.submit_trajectories("maze", [[("b", "S")]], tags={"task": "3"})
    return client


def test_both_submits_carry_tags_and_the_ledger_filters_by_them(store: PriorClient) -> None:
    ledger = list(store.iter_contributions("maze"))
    assert [c.tags for c in ledger] == [{"task": "1", "run": "r"}, {"task": "2", "run": "r"}, {"task": "3"}]
    assert [c.version for c in store.iter_contributions("maze", tags={"run": "r"})] == [1, 2]
    assert [c.version for c in store.list_contributions("maze", tags=["run:r", "task:2"]).contributions] == [
        2
    ]


def test_a_chunked_submission_tags_every_chunk(http: TestClient) -> None:
    client = PriorClient(http_client=http, chunk_rows=2)
    client.create_domain("maze", ACTIONS, pseudocount=1.0)
    chunks = client.submit_q_function("maze", np.eye(4)[[0, 1, 2, 3, 0]], list("abcde"), tags={"task": "9"})
    assert len(chunks) == 3 and all(c.tags == {"task": "9"} for c in chunks)


def test_priors_and_snapshots_as_of_a_version(store: PriorClient) -> None:
    past = store.priors("maze", ["a", "b"], mode="alpha", as_of=1)
    assert past.version == 1 and past.excluded is None
    np.testing.assert_array_equal(past.priors, [[2, 1, 1, 1], [1, 1, 1, 1]])
    snapshot = store.snapshot("maze", as_of=2)
    assert snapshot is not None and snapshot["version"] == 2 and snapshot["observations"] == ["a"]
    np.testing.assert_array_equal(snapshot["alpha"], [[2, 1, 2, 1]])
    assert store.snapshot("maze", snapshot["etag"], as_of=2) is None  # a 304


@pytest.mark.parametrize("fmt", ["npz", "json"])
def test_a_leave_one_out_snapshot_names_what_it_left_out(store: PriorClient, fmt) -> None:
    snapshot = store.snapshot("maze", format=fmt, exclude_tags={"task": "1"})
    assert snapshot is not None and snapshot["version"] == 3
    assert snapshot["excluded"] == [1]
    np.testing.assert_array_equal(snapshot["alpha"], [[1, 1, 2, 1], [1, 2, 1, 1]])
    only = store.snapshot("maze", format=fmt, as_of=3, only_tags=["task:3"])
    assert only is not None and only["observations"] == ["b"] and only["excluded"] == [1, 2]


def test_priors_exclude_by_id_and_refuse_a_future_version(store: PriorClient) -> None:
    without = store.priors("maze", ["a"], mode="alpha", exclude=[2])
    assert without.excluded == [2]
    np.testing.assert_array_equal(without.priors, [[2, 1, 1, 1]])
    with pytest.raises(UnprocessableEntityError) as error:
        store.priors("maze", ["a"], as_of=4)
    assert error.value.details == {"as_of": 4, "version": 3}


async def test_the_async_client_takes_the_same_filters(http: TestClient) -> None:
    transport = httpx.ASGITransport(app=http.app)
    async with httpx.AsyncClient(transport=transport, base_url="http://store") as raw:
        client = AsyncPriorClient(http_client=raw)
        await client.create_domain("maze", ACTIONS, pseudocount=1.0)
        await client.submit_q_function("maze", np.array([NORTH]), ["a"], tags={"task": "1"})
        await client.submit_trajectories("maze", [[("a", "E")]], tags={"task": "2"})
        priors = await client.priors("maze", ["a"], mode="alpha", as_of=2, exclude_tags=["task:2"])
        assert priors.excluded == [2]
        np.testing.assert_array_equal(priors.priors, [[2, 1, 1, 1]])
        snapshot = await client.snapshot("maze", as_of=1)
        assert snapshot is not None and snapshot["version"] == 1
        tagged = [c.tags async for c in client.iter_contributions("maze", tags={"task": "2"})]
        assert tagged == [{"task": "2"}]


def test_a_pinned_remote_prior_never_moves_past_its_version(store: PriorClient, http: TestClient) -> None:
    responses: list[httpx.Response] = []
    http.event_hooks["response"].append(responses.append)
    pinned = RemotePrior(store, "maze", as_of=1, refresh_every=0.001)
    live = RemotePrior(store, "maze")
    assert pinned.pinned() == 1 and live.pinned() == 3
    before = len(responses)
    store.submit_q_function("maze", np.array([EAST]), ["a"])
    assert pinned.refresh() is False and live.refresh() is True
    for _ in range(100):
        pinned.probs("a")
    assert len(responses) == before + 2  # the new submission and the live prior's download
    np.testing.assert_array_equal(pinned.probs("a"), [0.4, 0.2, 0.2, 0.2])
    assert pinned.pinned() == 1 and pinned.requests == 1


def test_a_remote_prior_pinned_to_its_own_version_rebuilds_it_exactly(store: PriorClient) -> None:
    leave_out = RemotePrior(store, "maze", exclude_tags={"task": "2"})
    assert leave_out.excluded == [2]
    store.submit_q_function("maze", np.array([EAST]), ["b"], tags={"task": "4"})
    again = RemotePrior(store, "maze", as_of=leave_out.pinned(), exclude_tags={"task": "2"})
    assert again.pinned() == leave_out.pinned() == 3
    for key in ("a", "b", "c"):
        np.testing.assert_array_equal(again.probs(key), leave_out.probs(key))
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    assert [again.sample("a", rng_a) for _ in range(50)] == [leave_out.sample("a", rng_b) for _ in range(50)]
