"""Decay by version: each contribution counts 2^(-(V - v_c)/H) of its delta in a read as of V,
checked against a ledger decayed by hand; without a half-life every read is as it was."""

import io
import json
import re

import numpy as np
import pytest
from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.settings import Settings

ACTIONS = ["N", "S", "E", "W"]
BASE = "/v1/domains/grid"
ONE_HOT = {"N": [1, 0, 0, 0], "S": [0, 1, 0, 0], "E": [0, 0, 1, 0], "W": [0, 0, 0, 1]}


@pytest.fixture
def store(database_url):
    with TestClient(create_app(Settings(database_url=database_url, checkpoint_every=2))) as http:
        yield http


def create(http, name, **extra):
    body = {"name": name, "actions": ACTIONS, "pseudocount": 1.0, **extra}
    response = http.post("/v1/domains", json=body)
    assert response.status_code == 201, response.text
    return response.json()


def q_function(http, name, rows, weight=1.0, tags=None):
    body = {
        "observations": [key for key, _ in rows],
        "q": [ONE_HOT[action] for _, action in rows],
        "weight": weight,
        "tags": tags or {},
    }
    response = http.post(f"/v1/domains/{name}/q-functions", json=body)
    assert response.status_code == 201, response.text
    return response.json()["id"]


def fill(http, name):
    """Five versions:

    v1 c1  x: N+1
    v2 c2  x: S+1, y: N+1          tags task=2
    v3 c3  y: E+2 (weight 2)       tags task=3
    v4     c1 retracted
    v5 c4  x: W+1                  tags task=3
    """
    c1 = q_function(http, name, [("x", "N")])
    c2 = q_function(http, name, [("x", "S"), ("y", "N")], tags={"task": "2"})
    c3 = q_function(http, name, [("y", "E")], weight=2.0, tags={"task": "3"})
    assert http.delete(f"/v1/domains/{name}/contributions/{c1}").status_code == 200
    c4 = q_function(http, name, [("x", "W")], tags={"task": "3"})
    return {"c1": c1, "c2": c2, "c3": c3, "c4": c4}


@pytest.fixture
def ledger(store):
    create(store, "grid")
    return store, fill(store, "grid")


# The same ledger decayed by hand (alpha0 = 1 per action; "eff" sums the decayed counts):
#   V=5, H=1: live c2 (2^-3), c3 (2^-2), c4 (2^0)
#     x: S .125, W 1         y: N .125, E .25*2
#   V=3, H=1: live c1 (2^-2), c2 (2^-1), c3 (2^0)
#     x: N .25, S .5         y: N .5, E 2
#   V=4, H=1: c1 retracted at 4; live c2 (2^-2), c3 (2^-1)
#     x: S .25               y: N .25, E 1
#   V=5, H=2: live c2 (2^-1.5), c3 (2^-1), c4 (2^0)
#     x: S 2^-1.5, W 1       y: N 2^-1.5, E 1
R = 2**-1.5
DECAYED = {
    (None, 1.0): ({"x": [1, 1.125, 1, 2], "y": [1.125, 1, 1.5, 1]}, {"x": 1.125, "y": 0.625}),
    (3, 1.0): ({"x": [1.25, 1.5, 1, 1], "y": [1.5, 1, 3, 1]}, {"x": 0.75, "y": 2.5}),
    (4, 1.0): ({"x": [1, 1.25, 1, 1], "y": [1.25, 1, 2, 1]}, {"x": 0.25, "y": 1.25}),
    (None, 2.0): ({"x": [1, 1 + R, 1, 2], "y": [1 + R, 1, 2, 1]}, {"x": 1 + R, "y": R + 1}),
}


def alpha_of(http, name="grid", **params):
    response = http.get(
        f"/v1/domains/{name}/priors", params={"obs": ["x", "y", "z"], "mode": "alpha", **params}
    )
    assert response.status_code == 200, response.text
    return response.json()


@pytest.mark.parametrize(("as_of", "half_life"), sorted(DECAYED, key=str))
def test_decayed_priors_match_the_hand_decayed_ledger(ledger, as_of, half_life):
    http, _ = ledger
    alpha, effective = DECAYED[(as_of, half_life)]
    params = {"half_life": half_life, **({} if as_of is None else {"as_of": as_of})}
    body = alpha_of(http, **params)
    assert body["version"] == (5 if as_of is None else as_of)
    np.testing.assert_allclose(body["priors"], [alpha["x"], alpha["y"], [1, 1, 1, 1]], rtol=1e-12)
    assert body["known"] == [True, True, False]
    assert body["half_life"] == half_life
    np.testing.assert_allclose(body["effective_counts"], [effective["x"], effective["y"], 0.0], rtol=1e-12)
    posted = http.post(
        f"{BASE}/priors/query", json={"observations": ["x", "y", "z"], "mode": "alpha", **params}
    ).json()
    assert posted == body


def test_decay_composes_with_exclusions(ledger):
    http, ids = ledger
    # V=5, H=1 without task=3 (c3, c4): only c2, at 2^-3.
    body = alpha_of(http, half_life=1, exclude_tag="task:3")
    assert body["priors"] == [[1, 1.125, 1, 1], [1.125, 1, 1, 1], [1, 1, 1, 1]]
    assert body["effective_counts"] == [0.125, 0.125, 0.0]
    assert body["excluded"] == [ids["c3"], ids["c4"]]
    # As of 3, H=2, only task=3: c3 alone, applied at 3 (weight 2^0): y: E+2; c1 and c2 left out.
    body = alpha_of(http, half_life=2, as_of=3, only_tag="task:3")
    assert body["priors"] == [[1, 1, 1, 1], [1, 1, 3, 1], [1, 1, 1, 1]]
    assert body["known"] == [False, True, False]
    assert body["excluded"] == [ids["c1"], ids["c2"]]
    # As of 4, H=1, without c2: c3 alone at 2^-1.
    body = alpha_of(http, half_life=1, as_of=4, exclude=ids["c2"])
    assert body["priors"] == [[1, 1, 1, 1], [1, 1, 2, 1], [1, 1, 1, 1]]
    assert body["excluded"] == [ids["c2"]]


def test_the_snapshot_decays_as_the_priors_do(ledger):
    http, _ = ledger
    body = http.get(f"{BASE}/snapshot", params={"half_life": 1}).json()
    alpha, effective = DECAYED[(None, 1.0)]
    assert body["observations"] == ["x", "y"] and body["alpha0"] == [1, 1, 1, 1]
    assert body["alpha"] == [alpha["x"], alpha["y"]]
    assert body["half_life"] == 1.0 and body["effective_counts"] == [effective["x"], effective["y"]]
    npz = http.get(f"{BASE}/snapshot", params={"half_life": 1, "format": "npz"}).content
    with np.load(io.BytesIO(npz)) as arrays:
        np.testing.assert_array_equal(arrays["alpha"], body["alpha"])
        assert float(arrays["half_life"]) == 1.0
        np.testing.assert_array_equal(arrays["effective_counts"], body["effective_counts"])


def test_a_domain_with_a_half_life_decays_by_it_unless_a_read_asks_otherwise(store):
    created = create(store, "fade", half_life=1)
    assert created["half_life"] == 1.0
    assert store.get("/v1/domains/fade").json()["half_life"] == 1.0
    fill(store, "fade")
    create(store, "grid")
    fill(store, "grid")
    assert alpha_of(store, "fade") == alpha_of(store, "fade", half_life=1)
    assert alpha_of(store, "fade", half_life=2)["half_life"] == 2.0
    # half_life=inf reads the counts undecayed: the body of a domain without a half-life.
    for path, params in (("priors", {"obs": ["x", "y"]}), ("snapshot", {}), ("snapshot", {"as_of": 3})):
        undecayed = store.get(f"{BASE}/{path}", params=params)
        asked = store.get(f"/v1/domains/fade/{path}", params={**params, "half_life": "inf"})
        assert asked.content == undecayed.content.replace(b'"domain":"grid"', b'"domain":"fade"')
        assert "half_life" not in asked.json()
    # The live read comes from the decayed counts the writes keep, the past one from the
    # ledger: equal to rounding, so tagged apart (no `.h`: not read from the ledger).
    snap = store.get("/v1/domains/fade/snapshot")
    assert snap.json()["half_life"] == 1.0 and snap.headers["ETag"].endswith('.5.d1.0"')
    replayed = store.get("/v1/domains/fade/snapshot", params={"as_of": 5})
    assert replayed.headers["ETag"].endswith('.5.h.d1.0"')
    np.testing.assert_allclose(snap.json()["alpha"], replayed.json()["alpha"], rtol=1e-12)


READS = [
    ("priors", {"obs": ["x", "y", "z"]}),
    ("priors", {"obs": ["x"], "as_of": 3, "exclude_tag": "task:2"}),
    ("snapshot", {}),
    ("snapshot", {"format": "npz"}),
    ("snapshot", {"as_of": 4}),
    ("snapshot", {"only_tag": "task:3"}),
]


@pytest.mark.parametrize(("path", "params"), READS)
def test_without_a_half_life_or_with_inf_a_read_is_as_it_was(ledger, path, params):
    """No half-life (neither the domain's nor the request's) leaves a read's body and ETag
    exactly as before decay existed; `inf` asks for that same read."""
    http, _ = ledger
    plain = http.get(f"{BASE}/{path}", params=params)
    infinite = http.get(f"{BASE}/{path}", params={**params, "half_life": "inf"})
    assert plain.status_code == infinite.status_code == 200
    assert plain.content == infinite.content
    assert plain.headers.get("ETag") == infinite.headers.get("ETag")
    if "ETag" in plain.headers:  # no half-life named: id, epoch, version, how the ledger was read
        assert re.fullmatch(r'"\d+\.[0-9a-f]{16}\.\d+(\.h|\.x[0-9a-f]{16})?"', plain.headers["ETag"])
    if "npz" not in params.values():
        assert "half_life" not in plain.json() and "effective_counts" not in plain.json()


@pytest.mark.parametrize(("path", "params"), [r for r in READS if "npz" not in r[1].values()])
def test_a_very_long_half_life_is_the_undecayed_read_to_rounding(ledger, path, params):
    http, _ = ledger
    plain = http.get(f"{BASE}/{path}", params=params).json()
    slow = http.get(f"{BASE}/{path}", params={**params, "half_life": 1e12}).json()
    field = "priors" if path == "priors" else "alpha"
    np.testing.assert_allclose(slow[field], plain[field], rtol=1e-9)
    assert slow.get("observations") == plain.get("observations") and slow.get("known") == plain.get("known")


def test_decayed_snapshots_revalidate_under_tags_that_name_the_half_life(ledger):
    http, ids = ledger
    first = http.get(f"{BASE}/snapshot", params={"half_life": 1})
    tag = first.headers["ETag"]
    assert tag.endswith('.5.h.d1.0"') and "Cache-Control" not in first.headers
    again = http.get(f"{BASE}/snapshot", params={"half_life": 1}, headers={"If-None-Match": tag})
    assert again.status_code == 304 and again.headers["ETag"] == tag
    other = http.get(f"{BASE}/snapshot", params={"half_life": 2}, headers={"If-None-Match": tag})
    assert other.status_code == 200 and other.headers["ETag"] != tag
    undecayed = http.get(f"{BASE}/snapshot", headers={"If-None-Match": tag})
    assert undecayed.status_code == 200 and undecayed.headers["ETag"] != tag
    filtered = http.get(f"{BASE}/snapshot", params={"half_life": 1, "exclude": ids["c2"]})
    assert ".x" in filtered.headers["ETag"] and filtered.headers["ETag"].endswith('.d1.0"')
    # A past decayed read never changes: immutable, and still current after a write.
    past = http.get(f"{BASE}/snapshot", params={"half_life": 1, "as_of": 3})
    assert past.headers["Cache-Control"] == "max-age=31536000, immutable"
    q_function(http, "grid", [("z", "N")])
    held = {"If-None-Match": past.headers["ETag"]}
    assert http.get(f"{BASE}/snapshot", params={"half_life": 1, "as_of": 3}, headers=held).status_code == 304
    moved = http.get(f"{BASE}/snapshot", params={"half_life": 1}, headers={"If-None-Match": tag})
    assert moved.status_code == 200 and moved.headers["ETag"].endswith('.6.h.d1.0"')


BAD_HALF_LIVES = ["0", "-1", "nan", "NaN", "abc", "", "1e13", "-inf"]


@pytest.mark.parametrize("value", BAD_HALF_LIVES)
def test_a_bad_half_life_on_a_read_is_a_422(ledger, value):
    http, _ = ledger
    for path, params in (("priors", {"obs": ["x"]}), ("snapshot", {})):
        response = http.get(f"{BASE}/{path}", params={**params, "half_life": value})
        assert response.status_code == 422, response.text
        assert response.json()["error"]["type"] == "invalid_input"
    twice = http.get(f"{BASE}/snapshot", params={"half_life": ["1", "2"]})
    assert twice.status_code == 422


@pytest.mark.parametrize("value", [0, -1, "nan", "abc", "-inf", 1e13, None])
def test_a_bad_half_life_in_a_query_body_is_a_422(ledger, value):
    http, _ = ledger
    body = {"observations": ["x"], "half_life": value}
    if value is None:
        response = http.post(
            f"{BASE}/priors/query",
            content=b'{"observations": ["x"], "half_life": NaN}',
            headers={"content-type": "application/json"},
        )
    else:
        response = http.post(f"{BASE}/priors/query", json=body)
    assert response.status_code == 422, response.text
    assert response.json()["error"]["type"] == "invalid_input"


@pytest.mark.parametrize("value", [0, -1, "1", "inf", 1e13])
def test_a_bad_half_life_on_creation_is_a_422_and_creates_nothing(store, value):
    body = {"name": "fade", "actions": ACTIONS, "half_life": value}
    response = store.post("/v1/domains", json=body)
    assert response.status_code == 422, response.text
    assert response.json()["error"]["type"] == "invalid_input"
    nan = store.post(
        "/v1/domains",
        content=b'{"name": "fade", "actions": ["N", "S"], "half_life": NaN}',
        headers={"content-type": "application/json"},
    )
    assert nan.status_code == 422
    assert store.get("/v1/domains/fade").status_code == 404


def test_export_and_import_carry_the_half_life_and_refuse_a_bad_one(tmp_path, store):
    create(store, "fade", half_life=3)
    fill(store, "fade")
    document = store.get("/v1/domains/fade/export").json()
    assert document["domain"]["half_life"] == 3.0
    with TestClient(create_app(Settings(database_url=f"sqlite:///{tmp_path / 'other.sqlite'}"))) as other:
        bad = {**document, "domain": {**document["domain"], "half_life": -1}}
        assert other.post("/v1/import", content=json.dumps(bad)).status_code == 422
        assert other.get("/v1/domains/fade").status_code == 404
        assert other.post("/v1/import", content=json.dumps(document)).status_code in (200, 201)
        assert other.get("/v1/domains/fade").json()["half_life"] == 3.0
        params = {"obs": ["x", "y"], "mode": "alpha"}
        assert (
            other.get("/v1/domains/fade/priors", params=params).json()
            == store.get("/v1/domains/fade/priors", params=params).json()
        )
        changed = {**document, "domain": {**document["domain"], "half_life": 4}}
        assert other.post("/v1/import", content=json.dumps(changed)).status_code == 409
