"""The npz answer of POST /priors/query: the JSON answer's fields, member for member, for every
kind of read (live, past, filtered, decayed), chosen by the Accept header; errors stay JSON."""

import io

import numpy as np
import pytest
from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.settings import Settings

ACTIONS = ["N", "S", "E", "W"]
NPZ = "application/x-npz"
QUERY = "/v1/domains/{}/priors/query"
#: Keys the SQLite statement passes as one JSON array: quotes, escapes, control characters,
#: text that looks like JSON or SQL, and characters past the BMP.
ODD_KEYS = [
    'q"uote',
    "back\\slash",
    "tab\there",
    "new\nline",
    "\x01",
    "5",
    "null",
    "[1]",
    "é",
    "🙂",
    "a' OR 1",
]


@pytest.fixture
def store(database_url):
    with TestClient(create_app(Settings(database_url=database_url, checkpoint_every=2))) as http:
        yield http


def q_function(http, name, observations, actions, tags=None):
    q = [[1.0 if a == action else 0.0 for a in ACTIONS] for action in actions]
    body = {"observations": observations, "q": q, "tags": tags or {}}
    response = http.post(f"/v1/domains/{name}/q-functions", json=body)
    assert response.status_code == 201, response.text
    return response.json()["id"]


@pytest.fixture
def ledger(store):
    """Four versions of "grid": c1 (task 1) and c2 (task 2) count, c3 (task 2) is retracted."""
    assert store.post("/v1/domains", json={"name": "grid", "actions": ACTIONS}).status_code == 201
    c1 = q_function(store, "grid", ["x", "y", *ODD_KEYS], ["N", "S", *["E"] * len(ODD_KEYS)], {"task": "1"})
    c2 = q_function(store, "grid", ["x", "z"], ["W", "W"], {"task": "2"})
    c3 = q_function(store, "grid", ["y"], ["N"], {"task": "2"})
    assert store.delete(f"/v1/domains/grid/contributions/{c3}").status_code == 200
    return store, {"c1": c1, "c2": c2, "c3": c3}


def both(http, body, name="grid"):
    """The same query answered as JSON and as npz: both responses, and the npz's members."""
    as_json = http.post(QUERY.format(name), json=body)
    as_npz = http.post(QUERY.format(name), json=body, headers={"Accept": NPZ})
    assert as_json.status_code == as_npz.status_code == 200, (as_json.text, as_npz.text)
    assert as_json.headers["content-type"] == "application/json"
    assert as_npz.headers["content-type"] == NPZ
    with np.load(io.BytesIO(as_npz.content), allow_pickle=False) as data:
        members = {name: data[name] for name in data.files}
    return as_json, as_npz, members


def assert_same_answer(answer: dict, members: dict) -> None:
    """Every JSON field is an npz member holding the same value, and nothing else is there."""
    observations = members.pop("observations", None)
    if observations is None:  # one long key: the keys' UTF-8 back to back, and where each ends
        raw, ends = members.pop("observations_utf8").tobytes(), members.pop("observations_end")
        starts = [0, *ends[:-1].tolist()]
        observations = [raw[s:e].decode() for s, e in zip(starts, ends.tolist(), strict=True)]
    else:
        observations = observations.tolist()
    assert observations == answer["observations"]
    assert set(members) == set(answer) - {"observations"}
    assert str(members["domain"]) == answer["domain"]
    assert str(members["mode"]) == answer["mode"]
    assert members["version"].dtype == np.int64 and int(members["version"]) == answer["version"]
    assert members["actions"].tolist() == answer["actions"]
    assert members["priors"].dtype == np.float64
    assert members["priors"].shape == (len(answer["observations"]), len(answer["actions"]))
    assert members["priors"].tolist() == answer["priors"]  # to the bit: JSON floats round-trip
    assert members["known"].dtype == np.bool_ and members["known"].tolist() == answer["known"]
    if "excluded" in answer:
        assert members["excluded"].tolist() == answer["excluded"]
    if "half_life" in answer:
        assert float(members["half_life"]) == answer["half_life"]
        assert members["effective_counts"].tolist() == answer["effective_counts"]


ASKED = ["x", "y", "z", "never", "x", *ODD_KEYS, "never"]


@pytest.mark.parametrize(
    "query",
    [
        {"mode": "mean"},
        {"mode": "alpha"},
        {"mode": "sample", "seed": 7},
        {"mode": "alpha", "as_of": 2},
        {"mode": "sample", "seed": 3, "as_of": 3},
        {"mode": "alpha", "exclude": ["c1"]},
        {"mode": "mean", "exclude_tag": ["task:1"]},
        {"mode": "alpha", "only_tag": ["task:2"], "as_of": 3},
        {"mode": "alpha", "half_life": 1.0},
        {"mode": "sample", "seed": 1, "half_life": 2.0, "as_of": 2},
    ],
    ids=lambda query: ",".join(f"{k}={v}" for k, v in query.items()),
)
def test_the_npz_answer_holds_what_the_json_answer_does(ledger, query):
    http, ids = ledger
    if "exclude" in query:
        query = {**query, "exclude": [ids[name] for name in query["exclude"]]}
    as_json, as_npz, members = both(http, {"observations": ASKED, **query})
    answer = as_json.json()
    assert_same_answer(answer, members)
    # What caches see is the same: a past read is immutable, a live one carries no cache headers.
    for header in ("cache-control", "etag"):
        assert as_json.headers.get(header) == as_npz.headers.get(header)
    assert ("as_of" in query) == (as_npz.headers.get("cache-control") == "max-age=31536000, immutable")


def test_odd_keys_are_found_and_unknown_ones_are_not(ledger):
    http, _ = ledger
    _, _, members = both(http, {"observations": ASKED, "mode": "alpha"})
    known = dict(zip(ASKED, members["known"].tolist(), strict=True))
    assert known == {key: key != "never" for key in ASKED}
    position = ASKED.index("🙂")
    assert members["priors"][position].tolist() == [0.25, 0.25, 1.25, 0.25]  # alpha0 0.25, E counted once


def test_a_decayed_domain_answers_its_decayed_counts_in_both(store):
    assert (
        store.post("/v1/domains", json={"name": "fade", "actions": ACTIONS, "half_life": 2.0}).status_code
        == 201
    )
    q_function(store, "fade", ["x", "y"], ["N", "S"])
    q_function(store, "fade", ["x"], ["E"])
    as_json, _, members = both(store, {"observations": ["x", "y", "never"], "mode": "alpha"}, "fade")
    answer = as_json.json()
    assert answer["half_life"] == 2.0 and "effective_counts" in answer
    assert_same_answer(answer, members)


def test_one_long_key_does_not_pad_every_other_observation(store):
    """5,000 short keys and one of 512 characters: fixed width would make the observations
    member 10 MB; the answer sends their UTF-8 (and where each ends) instead."""
    assert store.post("/v1/domains", json={"name": "long", "actions": ACTIONS}).status_code == 201
    long_key = "é" * 512
    q_function(store, "long", [long_key, "k1"], ["N", "S"])
    asked = [long_key, *(f"k{i}" for i in range(5_000))]
    as_json, as_npz, members = both(store, {"observations": asked, "mode": "alpha"}, "long")
    assert "observations_utf8" in members
    assert len(as_npz.content) < 1_000_000
    assert_same_answer(as_json.json(), members)


@pytest.mark.parametrize(
    ("accept", "media_type"),
    [
        (None, "application/json"),
        ("", "application/json"),
        ("*/*", "application/json"),
        ("application/*", "application/json"),
        ("text/html,application/xhtml+xml,*/*;q=0.8", "application/json"),
        ("application/json", "application/json"),
        ("application/x-npz;q=0.1, application/json", "application/json"),
        ("application/x-npz", NPZ),
        ("Application/X-NPZ", NPZ),
        ("application/x-npz, */*", NPZ),
        ("application/x-npz, application/json;q=0.5", NPZ),
        ("application/json;q=0, */*", NPZ),
        ("application/x-npz;q=nonsense, application/json", "application/json"),
    ],
)
def test_the_accept_header_picks_the_answer(ledger, accept, media_type):
    http, _ = ledger
    headers = {} if accept is None else {"Accept": accept}
    response = http.post(QUERY.format("grid"), json={"observations": ["x"]}, headers=headers)
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == media_type


def assert_error(response, status, error_type):
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == "application/json"
    body = response.json()
    assert set(body) == {"error"} and set(body["error"]) == {"type", "message", "details"}
    assert body["error"]["type"] == error_type
    return body["error"]


@pytest.mark.parametrize(
    "accept",
    [
        "text/csv",
        "garbage",
        "application/json;q=0",
        "application/x-npz;q=0, application/json;q=0",
        "application/x-npz;q=2",
    ],
)
def test_an_accept_of_neither_answer_is_a_406_naming_both(ledger, accept):
    http, _ = ledger
    response = http.post(QUERY.format("grid"), json={"observations": ["x"]}, headers={"Accept": accept})
    error = assert_error(response, 406, "not_acceptable")
    assert error["details"] == {"available": ["application/json", NPZ]}


@pytest.mark.parametrize(
    ("path", "body", "status", "error_type"),
    [
        (QUERY.format("nope"), {"observations": ["x"]}, 404, "not_found"),
        (QUERY.format("grid"), {"observations": ["x"], "mode": "median"}, 422, "invalid_input"),
        (QUERY.format("grid"), {"observations": []}, 422, "invalid_input"),
        (QUERY.format("grid"), {"observations": ["x"], "as_of": 99}, 422, "invalid_input"),
        (QUERY.format("grid"), {"observations": ["x"], "exclude": [99]}, 422, "invalid_input"),
    ],
)
def test_errors_of_an_npz_query_are_json_in_the_error_shape(ledger, path, body, status, error_type):
    http, _ = ledger
    assert_error(http.post(path, json=body, headers={"Accept": NPZ}), status, error_type)


def test_a_query_past_the_key_limit_is_refused_in_the_error_shape(database_url):
    settings = Settings(database_url=database_url, max_query_keys=3)
    with TestClient(create_app(settings)) as http:
        assert http.post("/v1/domains", json={"name": "grid", "actions": ACTIONS}).status_code == 201
        response = http.post(
            QUERY.format("grid"), json={"observations": list("abcd")}, headers={"Accept": NPZ}
        )
        assert_error(response, 422, "invalid_input")


def test_the_openapi_page_documents_the_npz_answer_and_the_406(store):
    operation = store.get("/openapi.json").json()["paths"]["/v1/domains/{name}/priors/query"]["post"]
    assert NPZ in operation["responses"]["200"]["content"]
    assert "application/json" in operation["responses"]["200"]["content"]
    assert "406" in operation["responses"]
