"""`GET /v1/domains/{name}/features`: feature importance from a domain's counts over any part
of its ledger, the same numbers the client computes for a local table, under the domain's
auth scopes, with ETags; bad input is a 4xx in the one error shape and changes nothing."""

import numpy as np
import pytest
from fastapi.testclient import TestClient

from actionpriors.features import FeatureLayout, importance
from priorstore.settings import Settings
from priorstore.store import api_keys

ACTIONS = ["N", "S", "E"]
LAYOUT = FeatureLayout.of([("side", "LR"), ("colour", "rgb")], "")
BASE = "/v1/domains/room"
KEYS = [f"room.v1:{side}{colour}" for side in "LR" for colour in "rgb"]
BY_SIDE = [[1, 0, 0] if key[-2] == "L" else [0, 1, 0] for key in KEYS]  # the side decides
BY_COLOUR = [[[1, 0, 0], [0, 1, 0], [0, 0, 1]]["rgb".index(key[-1])] for key in KEYS]  # the colour does


@pytest.fixture
def settings(database_url: str) -> Settings:
    """Keys take effect at once (no cached "auth is off")."""
    return Settings(database_url=database_url, auth_cache_seconds=0)


def create(http: TestClient, name: str = "room", **extra: object) -> None:
    body = {"name": name, "actions": ACTIONS, "encoder": "room.v1", "features": LAYOUT.to_wire(), **extra}
    response = http.post("/v1/domains", json=body)
    assert response.status_code == 201, response.text


def submit(http: TestClient, q: list[list[int]], task: str, times: int = 1) -> int:
    body = {"observations": KEYS * times, "q": q * times, "tags": {"task": task}}
    response = http.post(f"{BASE}/q-functions", json=body)
    assert response.status_code == 201, response.text
    return response.json()["id"]


def features(http: TestClient, query: str = "", **headers: str) -> dict:
    response = http.get(f"{BASE}/features{query}", headers=headers)
    assert response.status_code == 200, response.text
    return response.json() | {"etag": response.headers["ETag"]}


def assert_error(response, status: int, error_type: str) -> None:  # type: ignore[no-untyped-def]
    assert response.status_code == status, response.text
    assert response.json()["error"]["type"] == error_type


def test_the_ranking_follows_the_part_of_the_ledger_read(client: TestClient) -> None:
    create(client)
    first = submit(client, BY_SIDE, "side", times=3)
    second = submit(client, BY_COLOUR, "colour")
    by_side = features(client, "?only_tag=task:side")
    assert by_side["ranking"] == ["side", "colour"] and by_side["version"] == 2
    scores = {f["name"]: f["importance"] for f in by_side["features"]}
    assert scores["side"] > 0.3 and scores["colour"] <= 0
    assert features(client, f"?exclude={second}")["features"] == by_side["features"]
    assert features(client, "?as_of=1")["features"] == by_side["features"]
    assert features(client, "?exclude_tag=task:side")["ranking"] == ["colour", "side"]
    both = features(client)
    assert both["layout"] == LAYOUT.to_wire() and both["n_observations"] == 6 and both["n_unparsed"] == 0
    # The client's math on the same counts gives the same answer.
    counts = 3 * np.array(BY_SIDE, dtype=float) + np.array(BY_COLOUR, dtype=float)
    local = importance(LAYOUT, KEYS, counts, [1 / 3] * 3)
    assert [f["importance"] for f in both["features"]] == pytest.approx(local.importance, abs=1e-12)
    assert both["ranking"] == local.ranking
    assert [s["information"] for s in both["subsets"]] == pytest.approx(
        [s.information for s in local.subsets], abs=1e-12
    )
    assert first != second


def test_answers_are_tagged_and_revalidate(client: TestClient) -> None:
    create(client)
    submit(client, BY_SIDE, "side")
    live = features(client)
    assert client.get(f"{BASE}/features", headers={"If-None-Match": live["etag"]}).status_code == 304
    past = client.get(f"{BASE}/features?as_of=1")
    assert "immutable" in past.headers["Cache-Control"]
    submit(client, BY_COLOUR, "colour")
    assert features(client, **{"If-None-Match": live["etag"]})["version"] == 2  # a new version, a new answer
    assert (
        client.get(f"{BASE}/features?as_of=1", headers={"If-None-Match": past.headers["ETag"]}).status_code
        == 304
    )


def test_the_domain_records_its_layout_and_exports_it(client: TestClient) -> None:
    create(client)
    assert client.get(BASE).json()["features"] == LAYOUT.to_wire()
    assert client.get(f"{BASE}/export").json()["domain"]["features"] == LAYOUT.to_wire()
    response = client.post("/v1/domains", json={"name": "plain", "actions": ACTIONS})
    assert response.json()["features"] is None


SWAPPED = FeatureLayout.of([("colour", "rgb"), ("side", "LR")], "").to_wire()


@pytest.mark.parametrize("layout_here", [None, SWAPPED])
def test_an_import_into_a_domain_with_another_layout_is_a_conflict(
    client: TestClient, layout_here: dict | None
) -> None:
    """Keys read by another layout would rank and back off by the wrong features."""
    create(client)
    submit(client, BY_SIDE, "side")
    document = client.get(f"{BASE}/export").json()
    client.delete(BASE)
    here = {"name": "room", "actions": ACTIONS, "encoder": "room.v1", "features": layout_here}
    assert client.post("/v1/domains", json=here).status_code == 201
    assert_error(client.post("/v1/import", json=document), 409, "conflict")
    assert client.get(BASE).json()["version"] == 0
    client.delete(BASE)
    create(client)  # the same layout: the ledger merges
    assert client.post("/v1/import", json=document).status_code in (200, 201)
    assert client.get(BASE).json()["version"] == 1


@pytest.mark.parametrize(
    ("query", "error_type"),
    [
        ("?as_of=5", "invalid_input"),  # beyond the current version
        ("?exclude=99", "invalid_input"),  # not one of the domain's contributions
        ("?only_tag=task", "invalid_input"),  # not key:value
        ("?half_life=-1", "invalid_input"),
        ("?as_of=x", "invalid_input"),
    ],
)
def test_a_bad_filter_is_a_422(client: TestClient, query: str, error_type: str) -> None:
    create(client)
    submit(client, BY_SIDE, "side")
    assert_error(client.get(f"{BASE}/features{query}"), 422, error_type)


def test_a_domain_without_a_layout_or_none_at_all_is_refused(client: TestClient) -> None:
    assert_error(client.get("/v1/domains/nowhere/features"), 404, "not_found")
    assert (
        client.post(
            "/v1/domains", json={"name": "plain", "actions": ACTIONS, "encoder": "occ8.v1"}
        ).status_code
        == 201
    )
    response = client.get("/v1/domains/plain/features")
    assert_error(response, 409, "not_structured")
    assert response.json()["error"]["details"] == {"domain": "plain", "encoder": "occ8.v1"}


@pytest.mark.parametrize(
    "layout",
    [
        {"separator": "", "features": [{"name": "a", "values": ["0", "10"]}]},  # '' needs one character
        {"separator": ".", "features": [{"name": "a", "values": ["0"]}, {"name": "a", "values": ["1"]}]},
        {"separator": ".", "features": [{"name": "a", "values": ["0", "0"]}]},
        {"separator": ".", "features": [{"name": "a", "values": ["0.5"]}]},
        {"separator": ".", "features": []},
        {"separator": "::", "features": [{"name": "a", "values": ["0"]}]},
        {"features": [{"name": "a", "values": []}]},
        {"features": [{"name": "a", "values": ["0"], "extra": 1}]},
    ],
)
def test_a_bad_layout_is_refused_and_creates_nothing(client: TestClient, layout: dict) -> None:
    body = {"name": "room", "actions": ACTIONS, "encoder": "room.v1", "features": layout}
    assert_error(client.post("/v1/domains", json=body), 422, "invalid_input")
    assert_error(client.get(BASE), 404, "not_found")


def test_a_layout_needs_an_encoder(client: TestClient) -> None:
    body = {"name": "room", "actions": ACTIONS, "features": LAYOUT.to_wire()}
    assert_error(client.post("/v1/domains", json=body), 422, "invalid_input")


def test_features_are_read_under_the_domains_scopes(client: TestClient, engine) -> None:  # type: ignore[no-untyped-def]
    create(client)
    create(client, "other")
    submit(client, BY_SIDE, "side")
    reader, _ = api_keys.create(engine, "reader", "room")
    elsewhere, _ = api_keys.create(engine, "reader", "other")
    assert_error(client.get(f"{BASE}/features"), 401, "unauthorized")
    assert_error(
        client.get(f"{BASE}/features", headers={"Authorization": "Bearer nonsense"}), 401, "unauthorized"
    )
    denied = client.get(f"{BASE}/features", headers={"Authorization": f"Bearer {elsewhere}"})
    assert_error(denied, 403, "forbidden")
    allowed = client.get(f"{BASE}/features", headers={"Authorization": f"Bearer {reader}"})
    assert allowed.status_code == 200 and allowed.json()["ranking"][0] == "side"
