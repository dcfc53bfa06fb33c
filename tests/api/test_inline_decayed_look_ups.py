"""A replayed decayed look-up whose keys few small deltas touched is answered inline, without
the read lane; more deltas, or larger ones, go to the lane. Either way the answer is the
whole replay's (the snapshot's), to the bit."""

import pytest

from priorstore.reads import history

ACTIONS = ["N", "S", "E", "W"]
REPLAYED = [{"as_of": 7}, {"half_life": 0.5}, {"as_of": 6, "half_life": 4}]


def fill(http, touched_by_each):
    """Domain `fade` (half-life 2): contribution i touches the keys `touched_by_each(i)`, one
    cell each; the fourth is retracted."""
    assert (
        http.post(
            "/v1/domains", json={"name": "fade", "actions": ACTIONS, "pseudocount": 1.0, "half_life": 2.0}
        ).status_code
        == 201
    )
    ids = []
    for number in range(12):
        keys = touched_by_each(number)
        q = [[1.0 if a == (number + j) % 4 else 0.0 for a in range(4)] for j in range(len(keys))]
        body = {"observations": keys, "q": q, "weight": 1.0 + number}
        ids.append(http.post("/v1/domains/fade/q-functions", json=body).json()["id"])
    assert http.delete(f"/v1/domains/fade/contributions/{ids[3]}").status_code == 200


def assert_the_whole_replays(http, params, wanted):
    snapshot = http.get("/v1/domains/fade/snapshot", params=params).json()
    body = http.get("/v1/domains/fade/priors", params={**params, "obs": wanted, "mode": "alpha"}).json()
    whole = dict(zip(snapshot["observations"], snapshot["alpha"], strict=True))
    assert body["known"] == [key in whole for key in wanted]
    assert body["priors"] == [whole.get(key, [1.0] * 4) for key in wanted]
    effective = dict(zip(snapshot["observations"], snapshot["effective_counts"], strict=True))
    assert body["effective_counts"] == [effective.get(key, 0.0) for key in wanted]


def look_ups_in_lane(runs):
    return [key for key in runs if key[0] == "past"]


@pytest.mark.parametrize("params", REPLAYED)
def test_keys_few_deltas_touched_are_answered_inline(uncached_store, lane_runs, params, database_url):
    fill(uncached_store, lambda i: [f"k{i}", f"k{i + 1}", "shared"] if i < 6 else [f"k{i}"])
    assert_the_whole_replays(uncached_store, params, ["k2", "k3", "k9", "nowhere"])
    # PostgreSQL's look-ups take the pool, not the event loop: they keep the lane.
    assert len(look_ups_in_lane(lane_runs)) == (0 if database_url.startswith("sqlite") else 1)


@pytest.mark.parametrize("params", REPLAYED)
def test_a_key_more_deltas_touched_is_read_in_the_lane(uncached_store, lane_runs, params):
    fill(uncached_store, lambda i: [f"k{i}", "shared"])  # 12 > INLINE_DELTAS touched "shared"
    assert_the_whole_replays(uncached_store, params, ["shared", "k1"])
    assert len(look_ups_in_lane(lane_runs)) == 1


def test_larger_deltas_are_read_in_the_lane(uncached_store, lane_runs, monkeypatch, database_url):
    fill(uncached_store, lambda i: [f"k{i}", f"k{i + 1}"])
    bound = history.INLINE_DELTA_BYTES
    monkeypatch.setattr(history, "INLINE_DELTA_BYTES", 100)  # smaller than any stored delta
    assert_the_whole_replays(uncached_store, {"half_life": 0.5}, ["k2"])
    assert len(look_ups_in_lane(lane_runs)) == 1
    monkeypatch.setattr(history, "INLINE_DELTA_BYTES", bound)
    assert_the_whole_replays(uncached_store, {"half_life": 0.5}, ["k5"])
    assert len(look_ups_in_lane(lane_runs)) == (1 if database_url.startswith("sqlite") else 2)
