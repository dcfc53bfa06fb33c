"""The hot GET reads (priors and snapshot) answered in front of FastAPI: what stays the same for
a user (request ids, metrics, errors, the OpenAPI contract), the snapshot body cache, and the
event loop's own SQLite connection."""

import numpy as np
import pytest
from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.reads import inline_reads
from priorstore.reads.snapshot_cache import SnapshotCache
from priorstore.settings import Settings

ACTIONS = ["N", "S", "E", "W"]
PRIORS = "/v1/domains/grid/priors"
SNAPSHOT = "/v1/domains/grid/snapshot"


def _grid(client: TestClient) -> None:
    assert (
        client.post("/v1/domains", json={"name": "grid", "actions": ACTIONS, "pseudocount": 1.0}).status_code
        == 201
    )
    submit(client, ["a", "b"], [[1, 0, 0, 0], [0, 0, 2, 0]])


def submit(client: TestClient, observations: list[str], q: list[list[float]]) -> None:
    body = {"observations": observations, "q": q}
    assert client.post("/v1/domains/grid/q-functions", json=body).status_code == 201


@pytest.fixture
def grid(client: TestClient) -> TestClient:
    _grid(client)
    return client


def test_hot_reads_carry_a_request_id_and_are_counted_under_their_route(grid):
    mine = grid.get(PRIORS, params={"obs": "a"}, headers={"X-Request-ID": "learner-7"})
    assert mine.headers["x-request-id"] == "learner-7"
    assert len(grid.get(SNAPSHOT).headers["x-request-id"]) == 32
    metrics = grid.get("/metrics").text
    assert 'route="/v1/domains/{name}/priors",status="200"' in metrics
    assert 'route="/v1/domains/{name}/snapshot",status="200"' in metrics


def test_hot_reads_answer_errors_in_the_one_shape(grid):
    for response, status, error_type in (
        (grid.get("/v1/domains/nope/priors", params={"obs": "a"}), 404, "not_found"),
        (grid.get("/v1/domains/nope/snapshot"), 404, "not_found"),
        (grid.get(PRIORS, params={"obs": "a", "seed": "1e3"}), 422, "invalid_input"),
        (grid.get(SNAPSHOT, params={"format": "csv"}), 422, "invalid_input"),
        (grid.get("/v1/domains/-bad/priors", params={"obs": "a"}), 422, "invalid_input"),
        (grid.post(PRIORS, params={"obs": "a"}), 405, "method_not_allowed"),
    ):
        assert response.status_code == status, response.text
        assert set(response.json()["error"]) == {"type", "message", "details"}
        assert response.json()["error"]["type"] == error_type
    assert grid.post(PRIORS, params={"obs": "a"}).headers["allow"] == "GET"
    # A read that failed for the caller's reasons changes nothing and the next one works.
    assert grid.get(PRIORS, params={"obs": "a"}).json()["known"] == [True]


def test_the_openapi_page_describes_the_parameters_the_hot_reads_read(client):
    paths = client.app.openapi()["paths"]  # type: ignore[attr-defined]
    priors = {p["name"]: p for p in paths["/v1/domains/{name}/priors"]["get"]["parameters"]}
    snapshot = {p["name"]: p for p in paths["/v1/domains/{name}/snapshot"]["get"]["parameters"]}
    history = {"as_of", "exclude", "exclude_tag", "only_tag", "half_life", "min_version"}
    assert set(priors) == {"name", "obs", "mode", "seed"} | history
    assert set(snapshot) == {"name", "format", "If-None-Match"} | history
    assert priors["obs"]["required"] and priors["name"]["in"] == "path"
    assert priors["mode"]["schema"]["enum"] == ["mean", "sample", "alpha"]
    assert snapshot["If-None-Match"]["in"] == "header"
    responses = paths["/v1/domains/{name}/snapshot"]["get"]["responses"]
    assert {"200", "304", "401", "403", "404", "409", "422"} <= set(responses)


def test_a_repeated_snapshot_is_the_same_body_and_a_write_makes_a_new_one(grid):
    first, again = grid.get(SNAPSHOT), grid.get(SNAPSHOT)
    assert first.content == again.content and first.headers["etag"] == again.headers["etag"]
    submit(grid, ["c"], [[0, 1, 0, 0]])
    fresh = grid.get(SNAPSHOT)
    assert fresh.headers["etag"] != first.headers["etag"]
    assert "c" in fresh.json()["observations"] and fresh.json()["version"] == 2
    npz = grid.get(SNAPSHOT, params={"format": "npz"})
    assert npz.headers["content-type"] == "application/x-npz" and npz.content != fresh.content


def test_the_snapshot_cache_is_bounded_by_bytes_least_recently_used_out_first():
    cache = SnapshotCache(max_bytes=10)
    cache.put('"1"', "json", b"aaaa")
    cache.put('"2"', "json", b"bbbb")
    assert cache.get('"1"', "json") == b"aaaa"  # now the most recently used
    cache.put('"3"', "json", b"cccc")
    assert cache.get('"2"', "json") is None and cache.get('"1"', "json") == b"aaaa"
    assert cache.size <= 10
    cache.put('"4"', "json", b"x" * 11)  # larger than the bound: not kept, nothing evicted
    assert cache.get('"4"', "json") is None and cache.get('"3"', "json") == b"cccc"


def test_inline_reads_see_another_process_writes_at_once(tmp_path):
    """The event loop keeps one SQLite connection: each read must still see the latest commit,
    here one made by a second app on the same file (another worker or replica)."""
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    with (
        TestClient(create_app(Settings(database_url=url))) as reader,
        TestClient(create_app(Settings(database_url=url))) as writer,
    ):
        _grid(writer)
        tag = reader.get(SNAPSHOT).headers["etag"]
        assert reader.get(PRIORS, params={"obs": "c"}).json()["known"] == [False]
        submit(writer, ["c"], [[0, 0, 0, 1]])
        answer = reader.get(PRIORS, params={"obs": "c", "mode": "alpha"}).json()
        assert answer["known"] == [True] and answer["version"] == 2
        np.testing.assert_allclose(answer["priors"], [[1, 1, 1, 2]])
        assert reader.get(SNAPSHOT, headers={"If-None-Match": tag}).status_code == 200


def test_the_held_connection_is_closed_when_the_app_stops(tmp_path):
    with TestClient(create_app(Settings(database_url=f"sqlite:///{tmp_path / 's.sqlite'}"))) as client:
        _grid(client)
        client.get(PRIORS, params={"obs": "a"})
        engine = client.app.state.engine  # type: ignore[attr-defined]
        assert engine in inline_reads._held
    assert engine not in inline_reads._held


def test_a_snapshot_as_of_a_version_is_the_ledger_replay_even_after_the_live_one_was_cached(tmp_path):
    """At one version the live table and a replay agree only to rounding (0.1 + 0.3 + 0.001 - 0.1
    is not 0.3 + 0.001), and a run pinned to a version must reproduce to the bit: the cached live body
    must not answer an as-of request, and the two are tagged apart (one tag, one body)."""
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    with TestClient(create_app(Settings(database_url=url))) as client:
        assert (
            client.post(
                "/v1/domains", json={"name": "grid", "actions": ACTIONS, "pseudocount": 1.0}
            ).status_code
            == 201
        )
        ids = []
        for weight in (0.1, 0.3, 0.001):
            body = {"observations": ["a"], "q": [[1, 0, 0, 0]], "weight": weight}
            ids.append(client.post("/v1/domains/grid/q-functions", json=body).json()["id"])
        assert client.delete(f"/v1/domains/grid/contributions/{ids[0]}").status_code == 200
        live = client.get(SNAPSHOT)
        pinned = client.get(SNAPSHOT, params={"as_of": 4})
        assert pinned.headers["etag"] != live.headers["etag"]
    with TestClient(create_app(Settings(database_url=url))) as fresh:  # nothing cached
        replayed = fresh.get(SNAPSHOT, params={"as_of": 4})
    assert pinned.json()["alpha"] == replayed.json()["alpha"]


def test_the_hot_reads_refuse_a_domain_name_with_a_trailing_newline_as_every_route_does(
    client: TestClient,
) -> None:
    """Python's `$` matches before a final newline, so the hot GETs took `d\\n` for a name
    (a 404) where FastAPI's pattern refuses it (a 422)."""
    assert client.post("/v1/domains", json={"name": "d", "actions": ["a", "b"]}).status_code == 201
    for path in ("/v1/domains/d%0A", "/v1/domains/d%0A/priors?obs=x", "/v1/domains/d%0A/snapshot"):
        answer = client.get(path)
        assert answer.status_code == 422, path
        assert answer.json()["error"]["details"][0]["loc"] == ["path", "name"]
