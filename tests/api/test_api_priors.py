"""Serving priors: mean, alpha and samples, batched queries, and the cached snapshot."""

import io
import tracemalloc

import numpy as np
import pytest

ACTIONS = ["N", "S", "E", "W"]
PSEUDOCOUNT = [0.5, 1.0, 1.5, 2.0]
JSON = {"Content-Type": "application/json"}


@pytest.fixture
def grid(client):
    """A domain with per-action pseudocounts and known counts for "a" and "b"."""
    created = client.post(
        "/v1/domains", json={"name": "grid", "actions": ACTIONS, "pseudocount": PSEUDOCOUNT}
    )
    assert created.status_code == 201
    assert created.json()["pseudocount"] == PSEUDOCOUNT
    submitted = client.post(
        "/v1/domains/grid/q-functions",
        json={
            "observations": ["a", "a", "b"],
            "q": [[0, 0, 0, 1], [1, 0, 0, 0], [0, 2, 2, 0]],
            "weight": 2.0,
        },
    )
    assert submitted.status_code == 201
    return client


# counts a = [2, 0, 0, 2], b = [0, 1, 1, 0]; alpha = counts + PSEUDOCOUNT
ALPHA = {"a": [2.5, 1.0, 1.5, 4.0], "b": [0.5, 2.0, 2.5, 2.0]}


def priors(client, observations, **params):
    response = client.get("/v1/domains/grid/priors", params={"obs": observations, **params})
    assert response.status_code == 200, response.text
    return response.json()


def assert_error(response, status: int, error_type: str) -> None:
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"} and set(body["error"]) == {"type", "message", "details"}
    assert body["error"]["type"] == error_type


class TestPriorModes:
    def test_alpha_is_counts_plus_the_per_action_pseudocount(self, grid):
        body = priors(grid, ["a", "b"], mode="alpha")
        assert body["priors"] == [ALPHA["a"], ALPHA["b"]]
        assert body["known"] == [True, True]
        assert body["mode"] == "alpha"
        assert body["actions"] == ACTIONS
        assert body["observations"] == ["a", "b"]
        assert body["version"] == 1
        assert body["domain"] == "grid"

    def test_mean_is_the_normalised_alpha(self, grid):
        body = priors(grid, ["a", "b", "unseen"], mode="mean")
        expected = [np.divide(ALPHA[k], sum(ALPHA[k])) for k in ("a", "b")]
        expected.append(np.divide(PSEUDOCOUNT, sum(PSEUDOCOUNT)))
        np.testing.assert_allclose(body["priors"], expected, rtol=1e-12)
        assert body["known"] == [True, True, False]

    def test_mean_is_the_default_mode(self, grid):
        assert priors(grid, ["a"]) == priors(grid, ["a"], mode="mean")

    def test_unseen_observations_get_alpha0(self, grid):
        body = priors(grid, ["never", "seen"], mode="alpha")
        assert body["priors"] == [PSEUDOCOUNT, PSEUDOCOUNT]
        assert body["known"] == [False, False]

    def test_repeated_observations_are_answered_in_order(self, grid):
        body = priors(grid, ["b", "x", "a", "b", "x"], mode="alpha")
        assert body["observations"] == ["b", "x", "a", "b", "x"]
        assert body["priors"] == [ALPHA["b"], PSEUDOCOUNT, ALPHA["a"], ALPHA["b"], PSEUDOCOUNT]
        assert body["known"] == [True, False, True, True, False]

    def test_samples_are_distributions_reproducible_by_seed(self, grid):
        observations = ["a", "b", "unseen", "a"]
        first = priors(grid, observations, mode="sample", seed=11)
        theta = np.asarray(first["priors"])
        assert theta.shape == (4, 4)
        np.testing.assert_allclose(theta.sum(axis=1), 1.0)
        assert np.all(theta >= 0)
        assert first["known"] == [True, True, False, True]
        assert priors(grid, observations, mode="sample", seed=11)["priors"] == first["priors"]
        assert priors(grid, observations, mode="sample", seed=12)["priors"] != first["priors"]
        # rows are independent draws, even for one observation asked twice
        assert first["priors"][0] != first["priors"][3]

    def test_unseeded_samples_are_distributions(self, grid):
        theta = np.asarray(priors(grid, ["a", "b"], mode="sample")["priors"])
        np.testing.assert_allclose(theta.sum(axis=1), 1.0)

    def test_sample_follows_the_dirichlet(self, grid):
        query = {"observations": ["a"] * 4000, "mode": "sample", "seed": 3}
        theta = np.asarray(grid.post("/v1/domains/grid/priors/query", json=query).json()["priors"])
        np.testing.assert_allclose(theta.mean(axis=0), np.divide(ALPHA["a"], sum(ALPHA["a"])), atol=0.02)


class TestPriorQuery:
    @pytest.mark.parametrize("mode", ["mean", "alpha"])
    def test_post_query_equals_get(self, grid, mode):
        observations = ["a", "zz", "b", "a"]
        posted = grid.post("/v1/domains/grid/priors/query", json={"observations": observations, "mode": mode})
        assert posted.status_code == 200, posted.text
        assert posted.json() == priors(grid, observations, mode=mode)

    def test_post_query_samples_reproducibly(self, grid):
        query = {"observations": ["a", "b"], "mode": "sample", "seed": 5}
        first = grid.post("/v1/domains/grid/priors/query", json=query).json()
        assert grid.post("/v1/domains/grid/priors/query", json=query).json() == first
        assert first == priors(grid, ["a", "b"], mode="sample", seed=5)
        other = grid.post("/v1/domains/grid/priors/query", json={**query, "seed": 6}).json()
        assert other["priors"] != first["priors"]

    def test_priors_follow_new_contributions(self, grid):
        grid.post("/v1/domains/grid/q-functions", json={"observations": ["zz"], "q": [[0, 0, 1, 0]]})
        body = priors(grid, ["zz"], mode="alpha")
        assert body["priors"] == [[0.5, 1.0, 2.5, 2.0]]
        assert body["known"] == [True]
        assert body["version"] == 2

    def test_unknown_domain_is_not_found(self, client):
        assert_error(client.get("/v1/domains/nope/priors", params={"obs": "a"}), 404, "not_found")
        assert_error(
            client.post("/v1/domains/nope/priors/query", json={"observations": ["a"]}), 404, "not_found"
        )


def snapshot(client, **kwargs):
    return client.get("/v1/domains/grid/snapshot", **kwargs)


class TestSnapshot:
    def test_json_snapshot_holds_every_known_alpha(self, grid):
        response = snapshot(grid)
        assert response.status_code == 200
        body = response.json()
        assert body == {
            "domain": "grid",
            "version": 1,
            "actions": ACTIONS,
            "alpha0": PSEUDOCOUNT,
            "encoder": None,
            "observations": ["a", "b"],
            "alpha": [ALPHA["a"], ALPHA["b"]],
        }
        assert response.headers["ETag"]

    def test_npz_snapshot_equals_the_json_one(self, grid):
        response = snapshot(grid, params={"format": "npz"})
        assert response.status_code == 200
        assert response.headers["content-type"].startswith("application/x-npz")
        assert response.headers["ETag"] == snapshot(grid).headers["ETag"]
        with np.load(io.BytesIO(response.content), allow_pickle=False) as data:
            assert data["observations"].tolist() == ["a", "b"]
            np.testing.assert_array_equal(data["alpha"], [ALPHA["a"], ALPHA["b"]])
            np.testing.assert_array_equal(data["alpha0"], PSEUDOCOUNT)
            assert data["actions"].tolist() == ACTIONS
            assert int(data["version"]) == 1

    def test_an_empty_domain_has_an_empty_snapshot(self, client):
        client.post("/v1/domains", json={"name": "grid", "actions": ACTIONS})
        body = snapshot(client).json()
        assert body["observations"] == [] and body["alpha"] == [] and body["version"] == 0
        with np.load(io.BytesIO(snapshot(client, params={"format": "npz"}).content)) as data:
            assert data["alpha"].shape == (0, 4)

    @pytest.mark.parametrize("format", ["json", "npz"])
    def test_if_none_match_answers_304_until_a_write(self, grid, format):
        tag = snapshot(grid, params={"format": format}).headers["ETag"]
        cached = snapshot(grid, params={"format": format}, headers={"If-None-Match": tag})
        assert cached.status_code == 304
        assert cached.content == b""
        assert cached.headers["ETag"] == tag
        listed = snapshot(grid, params={"format": format}, headers={"If-None-Match": f'"other", {tag}'})
        assert listed.status_code == 304

        grid.post("/v1/domains/grid/q-functions", json={"observations": ["c"], "q": [[1, 0, 0, 0]]})
        fresh = snapshot(grid, params={"format": format}, headers={"If-None-Match": tag})
        assert fresh.status_code == 200
        assert fresh.headers["ETag"] != tag

    def test_etag_changes_after_a_retraction_and_stays_on_reads(self, grid):
        first = snapshot(grid).headers["ETag"]
        priors(grid, ["a"])
        assert snapshot(grid).headers["ETag"] == first
        contribution = grid.post(
            "/v1/domains/grid/q-functions", json={"observations": ["c"], "q": [[1, 0, 0, 0]]}
        ).json()
        second = snapshot(grid).headers["ETag"]
        grid.delete(f"/v1/domains/grid/contributions/{contribution['id']}")
        third = snapshot(grid)
        assert len({first, second, third.headers["ETag"]}) == 3
        # the counts are back where they were, the version moved on
        assert third.json()["observations"] == ["a", "b"]
        assert third.json()["version"] == 3

    def test_a_recreated_domain_never_matches_an_old_tag(self, grid):
        tag = snapshot(grid).headers["ETag"]
        assert grid.delete("/v1/domains/grid").status_code == 204
        grid.post("/v1/domains", json={"name": "grid", "actions": ACTIONS, "pseudocount": PSEUDOCOUNT})
        grid.post(
            "/v1/domains/grid/q-functions",
            json={
                "observations": ["a", "a", "b"],
                "q": [[0, 0, 0, 1], [1, 0, 0, 0], [0, 2, 2, 0]],
                "weight": 2.0,
            },
        )
        again = snapshot(grid, headers={"If-None-Match": tag})
        assert again.status_code == 200  # same version number, but another domain
        assert again.json()["version"] == 1

    def test_unknown_domain_is_not_found(self, client):
        assert_error(client.get("/v1/domains/nope/snapshot"), 404, "not_found")


def test_a_query_with_millions_of_ids_is_refused_by_its_size_before_it_is_parsed(grid):
    """Parsing 4 million ids would make as many objects (~150 MB) only to refuse them after."""
    body = b'{"observations": ["a"], "exclude": [' + b",".join([b"4321"] * 4_000_000) + b"]}"
    tracemalloc.start()
    try:
        response = grid.post("/v1/domains/grid/priors/query", content=body, headers=JSON)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert response.status_code == 413, response.text
    error = response.json()["error"]
    assert error["type"] == "payload_too_large" and error["details"]["max_values"] > 100_000
    assert peak < 4 * len(body)  # a few copies of the body, no parsed values


def test_commas_inside_observation_keys_do_not_count_as_values(grid):
    keys = [",".join(["a"] * 200) + f",{i}" for i in range(1000)]  # 200,000 commas in strings
    response = grid.post("/v1/domains/grid/priors/query", json={"observations": keys, "mode": "alpha"})
    assert response.status_code == 200, response.text
    assert response.json()["known"] == [False] * 1000
