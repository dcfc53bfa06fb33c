"""Every bad input is refused with its status and error type, in the one error shape, and
changes nothing: the domains, their versions, the counts and the ledger are as before.

Among them, client mistakes that used to be 500s (keys that are not Unicode, a NUL in stored
text, npz members that are not what their headers say), on both databases."""

import io
import json
import pickle
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine, create_engine, text

from priorstore.app import create_app
from priorstore.ops.verify import check_all
from priorstore.settings import Settings
from priorstore.store import api_keys

ACTIONS = ["N", "S", "E", "W"]
QF = "/v1/domains/grid/q-functions"
MAZE_QF = "/v1/domains/maze/q-functions"
TR = "/v1/domains/grid/trajectories"
PQ = "/v1/domains/grid/priors/query"
JSON = {"Content-Type": "application/json"}
NPZ = {"Content-Type": "application/x-npz"}


def npz(compressed: bool = False, **arrays: Any) -> bytes:
    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **arrays)
    return buffer.getvalue()


def steps(*actions: Any) -> dict[str, Any]:
    return {"trajectories": [[{"obs": f"o{i}", "action": a} for i, a in enumerate(actions)]]}


@dataclass(frozen=True)
class Case:
    id: str
    method: str
    path: str
    status: int
    type: str
    request: dict[str, Any] = field(default_factory=dict)


def case(id: str, method: str, path: str, status: int = 422, type: str = "invalid_input", **request: Any):
    return pytest.param(Case(id, method, path, status, type, request), id=id)


def q_json(id: str, body: dict[str, Any], status: int = 422, type: str = "invalid_input"):
    return case(id, "POST", QF, status, type, json=body)


def q_npz(id: str, body: bytes, params: dict[str, Any] | None = None):
    return case(id, "POST", QF, content=body, headers=NPZ, params=params or {})


def traj(id: str, body: dict[str, Any], status: int = 422, type: str = "invalid_input"):
    return case(id, "POST", TR, status, type, json=body)


def domain(id: str, body: dict[str, Any], status: int = 422, type: str = "invalid_input"):
    return case(id, "POST", "/v1/domains", status, type, json=body)


def raw_json(id: str, path: str, body: bytes):
    """Bytes sent as JSON: for what the json module will not write, like a bare NaN."""
    return case(id, "POST", path, content=body, headers=JSON)


def get(id: str, path: str, status: int = 422, type: str = "invalid_input", **params: Any):
    return case(id, "GET", path, status, type, params=params)


def query(id: str, body: dict[str, Any]):
    return case(id, "POST", PQ, json=body)


GOOD_Q = {"observations": ["a"], "q": [[1, 0, 0, 0]]}
GOOD_DOMAIN = {"name": "fresh", "actions": ACTIONS}
Q1 = np.array([[1.0, 0, 0, 0]])
A = np.array(["a"])
PRIORS = "/v1/domains/grid/priors"
LEDGER = "/v1/domains/grid/contributions"

CASES = [
    # --- Q-functions as JSON
    q_json("q-row-too-short", {"observations": ["a"], "q": [[1, 0, 0]]}),
    q_json("q-row-too-long", {"observations": ["a"], "q": [[1, 0, 0, 0, 0]]}),
    q_json("q-ragged", {"observations": ["a", "b"], "q": [[1, 0, 0, 0], [1, 0, 0]]}),
    q_json("q-not-a-matrix", {"observations": ["a"], "q": [1, 0, 0, 0]}),
    raw_json("q-nan-literal", QF, b'{"observations": ["a"], "q": [[NaN, 0, 0, 0]]}'),
    raw_json("q-inf-literal", QF, b'{"observations": ["a"], "q": [[Infinity, 0, 0, 0]]}'),
    raw_json("q-minus-inf-literal", QF, b'{"observations": ["a"], "q": [[0, -Infinity, 0, 0]]}'),
    raw_json("q-overflow-to-inf", QF, b'{"observations": ["a"], "q": [[1e400, 0, 0, 0]]}'),
    q_json("q-no-rows", {"observations": [], "q": []}),
    q_json("q-empty-row", {"observations": ["a"], "q": [[]]}),
    q_json("q-more-observations-than-rows", {"observations": ["a", "b"], "q": [[1, 0, 0, 0]]}),
    q_json("q-fewer-observations-than-rows", {"observations": ["a"], "q": [[1, 0, 0, 0], [0, 1, 0, 0]]}),
    q_json("q-no-observations", {"q": [[1, 0, 0, 0]]}),
    q_json("q-both-key-forms", {**GOOD_Q, "keys": ["a"], "obs_index": [0]}),
    q_json("q-keys-without-index", {"keys": ["a"], "q": [[1, 0, 0, 0]]}),
    q_json("q-index-out-of-range", {"keys": ["a"], "obs_index": [1], "q": [[1, 0, 0, 0]]}),
    q_json("q-index-negative", {"keys": ["a"], "obs_index": [-1], "q": [[1, 0, 0, 0]]}),
    q_json("q-index-beyond-int64", {"keys": ["a"], "obs_index": [2**70], "q": [[1, 0, 0, 0]]}),
    q_json("q-empty-key", {"observations": [""], "q": [[1, 0, 0, 0]]}),
    q_json("q-key-too-long", {"observations": ["k" * 513], "q": [[1, 0, 0, 0]]}),
    q_json("q-key-with-nul", {"observations": ["a\x00b"], "q": [[1, 0, 0, 0]]}),
    q_json("q-key-ending-in-nul", {"observations": ["a\x00"], "q": [[1, 0, 0, 0]]}),
    q_json("q-unknown-field", {**GOOD_Q, "obs": ["a"]}),
    q_json("q-bool-in-q", {"observations": ["a"], "q": [[True, False, False, False]]}),
    q_json("q-string-in-q", {"observations": ["a"], "q": [["1", 0, 0, 0]]}),
    q_json("q-bool-weight", {**GOOD_Q, "weight": True}),
    q_json("q-zero-weight", {**GOOD_Q, "weight": 0}),
    q_json("q-negative-weight", {**GOOD_Q, "weight": -1.0}),
    q_json("q-overflowing-weight", {**GOOD_Q, "weight": 1e300}),
    raw_json("q-nan-weight", QF, b'{"observations": ["a"], "q": [[1, 0, 0, 0]], "weight": NaN}'),
    q_json("q-label-too-long", {**GOOD_Q, "label": "x" * 257}),
    q_json("q-number-as-key", {"observations": [1], "q": [[1, 0, 0, 0]]}),
    raw_json("q-not-json", QF, b"observations=a"),
    raw_json("q-truncated-json", QF, b'{"observations": ["a"], "q": [[1, 0'),
    raw_json("q-json-array", QF, b"[]"),
    raw_json("q-empty-body", QF, b""),
    case("q-unknown-domain", "POST", "/v1/domains/nope/q-functions", 404, "not_found", json=GOOD_Q),
    case("q-invalid-domain-name", "POST", "/v1/domains/no%20pe/q-functions", json=GOOD_Q),
    case(
        "q-csv",
        "POST",
        QF,
        415,
        "unsupported_media_type",
        content=b"a,1,0",
        headers={"Content-Type": "text/csv"},
    ),
    case("q-form", "POST", QF, 415, "unsupported_media_type", data={"observations": "a"}),
    case("q-bad-idempotency-key", "POST", QF, json=GOOD_Q, headers={"Idempotency-Key": "k" * 257}),
    # --- Q-functions as npz
    q_npz("npz-random-bytes", np.random.default_rng(0).bytes(256)),
    q_npz("npz-empty-body", b""),
    q_npz("npz-json-body", b'{"observations": ["a"], "q": [[1, 0, 0, 0]]}'),
    q_npz("npz-missing-q", npz(obs=A)),
    q_npz("npz-missing-obs", npz(q=Q1)),
    q_npz("npz-keys-without-index", npz(keys=A, q=Q1)),
    q_npz("npz-extra-array", npz(obs=A, q=Q1, weight=np.array(2.0))),
    q_npz("npz-object-obs", npz(obs=np.array(["a"], dtype=object), q=Q1)),
    q_npz("npz-object-q", npz(obs=A, q=np.array([[1, 0, 0, 0]], dtype=object))),
    q_npz("npz-pickle-file", pickle.dumps({"obs": ["a"], "q": [[1, 0, 0, 0]]})),
    q_npz("npz-nan", npz(obs=A, q=np.array([[np.nan, 0, 0, 0]]))),
    q_npz("npz-inf", npz(obs=A, q=np.array([[0, np.inf, 0, 0]]))),
    q_npz("npz-q-1d", npz(obs=A, q=np.array([1.0, 0, 0, 0]))),
    q_npz("npz-q-3d", npz(obs=A, q=np.zeros((1, 4, 1)))),
    q_npz("npz-q-wrong-width", npz(obs=A, q=np.array([[1.0, 0, 0]]))),
    q_npz("npz-q-no-rows", npz(obs=np.array([], dtype=str), q=np.zeros((0, 4)))),
    q_npz("npz-q-bool", npz(obs=A, q=np.array([[True, False, False, False]]))),
    q_npz("npz-q-strings", npz(obs=A, q=np.array([["1", "0", "0", "0"]]))),
    q_npz("npz-q-complex", npz(obs=A, q=Q1.astype(np.complex128))),
    q_npz("npz-obs-count-mismatch", npz(obs=np.array(["a", "b"]), q=Q1)),
    q_npz("npz-obs-numbers", npz(obs=np.array([1]), q=Q1)),
    q_npz("npz-obs-2d", npz(obs=np.array([["a"]]), q=Q1)),
    q_npz("npz-obs-2d-bytes", npz(obs=np.array([[b"a"]]), q=Q1)),
    q_npz("npz-obs-bad-utf8", npz(obs=np.array([b"\xff\xfe"]), q=Q1)),
    q_npz("npz-obs-empty-key", npz(obs=np.array([""]), q=Q1)),
    q_npz("npz-obs-with-nul", npz(obs=np.array(["a\x00b"]), q=Q1)),
    q_npz("npz-index-float", npz(keys=A, obs_index=np.array([0.0]), q=Q1)),
    q_npz("npz-index-out-of-range", npz(keys=A, obs_index=np.array([3]), q=Q1)),
    q_npz("npz-index-negative", npz(keys=A, obs_index=np.array([-1]), q=Q1)),
    q_npz("npz-zero-weight", npz(obs=A, q=Q1), {"weight": 0}),
    q_npz("npz-nan-weight", npz(obs=A, q=Q1), {"weight": "nan"}),
    q_npz("npz-inf-weight", npz(obs=A, q=Q1), {"weight": "inf"}),
    q_npz("npz-overflowing-weight", npz(obs=A, q=Q1), {"weight": "1e300"}),
    q_npz("npz-text-weight", npz(obs=A, q=Q1), {"weight": "heavy"}),
    q_npz("npz-label-too-long", npz(obs=A, q=Q1), {"label": "x" * 257}),
    # --- trajectories
    traj("t-no-trajectories", {"trajectories": []}),
    traj("t-empty-trajectory", {"trajectories": [[]]}),
    traj("t-one-empty-trajectory", {"trajectories": [[{"obs": "a", "action": 0}], []]}),
    traj("t-unknown-action", steps("N", "up")),
    traj("t-index-out-of-range", steps(0, 4)),
    traj("t-negative-index", steps(-1)),
    traj("t-huge-index", steps(2**70)),
    traj("t-null-not-last", steps("N", None, "S")),
    traj("t-null-twice", steps(None, None)),
    traj("t-bool-action", steps(True)),
    traj("t-float-action", steps(1.0)),
    traj("t-missing-action", {"trajectories": [[{"obs": "a"}]]}),
    traj("t-missing-obs", {"trajectories": [[{"action": 0}]]}),
    traj("t-unknown-step-field", {"trajectories": [[{"obs": "a", "action": 0, "reward": 1}]]}),
    traj("t-unknown-field", {**steps(0), "rows": []}),
    traj("t-unknown-mode", {**steps(0), "mode": "first-visit"}),
    traj("t-zero-weight", {**steps(0), "weight": 0.0}),
    traj("t-bool-weight", {**steps(0), "weight": False}),
    traj("t-empty-obs", {"trajectories": [[{"obs": "", "action": 0}]]}),
    traj("t-nul-obs", {"trajectories": [[{"obs": "\x00", "action": 0}]]}),
    traj("t-steps-not-lists", {"trajectories": [{"obs": "a", "action": 0}]}),
    raw_json("t-nan-weight", TR, b'{"trajectories": [[{"obs": "a", "action": 0}]], "weight": NaN}'),
    case("t-npz", "POST", TR, 415, "unsupported_media_type", content=npz(obs=A, q=Q1), headers=NPZ),
    case("t-unknown-domain", "POST", "/v1/domains/nope/trajectories", 404, "not_found", json=steps(0)),
    # --- domains
    domain("d-duplicate-name", {"name": "grid", "actions": ["x", "y"]}, 409, "conflict"),
    domain("d-empty-name", {**GOOD_DOMAIN, "name": ""}),
    domain("d-name-with-space", {**GOOD_DOMAIN, "name": "my grid"}),
    domain("d-name-with-slash", {**GOOD_DOMAIN, "name": "a/b"}),
    domain("d-name-leading-dot", {**GOOD_DOMAIN, "name": ".hidden"}),
    domain("d-name-leading-dash", {**GOOD_DOMAIN, "name": "-x"}),
    domain("d-name-non-ascii", {**GOOD_DOMAIN, "name": "grille-é"}),
    domain("d-name-too-long", {**GOOD_DOMAIN, "name": "n" * 129}),
    domain("d-name-not-a-string", {**GOOD_DOMAIN, "name": 7}),
    domain("d-missing-name", {"actions": ACTIONS}),
    domain("d-duplicate-actions", {**GOOD_DOMAIN, "actions": ["N", "S", "N"]}),
    domain("d-one-action", {**GOOD_DOMAIN, "actions": ["N"]}),
    domain("d-no-actions", {**GOOD_DOMAIN, "actions": []}),
    domain("d-missing-actions", {"name": "fresh"}),
    domain("d-actions-as-string", {**GOOD_DOMAIN, "actions": "NSEW"}),
    domain("d-empty-action-name", {**GOOD_DOMAIN, "actions": ["N", ""]}),
    domain("d-too-many-actions", {**GOOD_DOMAIN, "actions": [f"a{i}" for i in range(1025)]}),
    domain("d-zero-pseudocount", {**GOOD_DOMAIN, "pseudocount": 0}),
    domain("d-negative-pseudocount", {**GOOD_DOMAIN, "pseudocount": -0.5}),
    domain("d-overflowing-pseudocount", {**GOOD_DOMAIN, "pseudocount": 1e300}),
    domain("d-bool-pseudocount", {**GOOD_DOMAIN, "pseudocount": True}),
    domain("d-pseudocount-list-with-zero", {**GOOD_DOMAIN, "pseudocount": [1, 1, 0, 1]}),
    domain("d-pseudocount-list-too-short", {**GOOD_DOMAIN, "pseudocount": [1, 1]}),
    domain("d-pseudocount-list-too-long", {**GOOD_DOMAIN, "pseudocount": [1, 1, 1, 1, 1]}),
    raw_json(
        "d-nan-pseudocount", "/v1/domains", b'{"name": "fresh", "actions": ["a", "b"], "pseudocount": NaN}'
    ),
    raw_json(
        "d-inf-pseudocount", "/v1/domains", b'{"name": "x", "actions": ["a", "b"], "pseudocount": Infinity}'
    ),
    raw_json(
        "d-nan-in-pseudocounts",
        "/v1/domains",
        b'{"name": "x", "actions": ["a", "b"], "pseudocount": [1, NaN]}',
    ),
    domain("d-unknown-tie-policy", {**GOOD_DOMAIN, "tie_policy": "random"}),
    domain("d-unknown-field", {**GOOD_DOMAIN, "alpha0": 1.0}),
    domain("d-description-too-long", {**GOOD_DOMAIN, "description": "d" * 4097}),
    raw_json("d-not-json", "/v1/domains", b"name=fresh"),
    # --- priors and snapshots
    get("p-no-obs", PRIORS),
    get("p-unknown-mode", PRIORS, obs="a", mode="max"),
    get("p-negative-seed", PRIORS, obs="a", seed=-1),
    get("p-huge-seed", PRIORS, obs="a", seed=2**64),
    get("p-text-seed", PRIORS, obs="a", seed="x"),
    get("p-empty-key", PRIORS, obs=""),
    get("p-key-too-long", PRIORS, obs="k" * 513),
    get("p-key-with-nul", PRIORS, obs="a\x00"),
    get("p-unknown-domain", "/v1/domains/nope/priors", 404, "not_found", obs="a"),
    query("pq-no-observations", {"observations": []}),
    query("pq-unknown-field", {"observations": ["a"], "obs": ["a"]}),
    query("pq-unknown-mode", {"observations": ["a"], "mode": "max"}),
    query("pq-bool-seed", {"observations": ["a"], "seed": True}),
    query("pq-float-seed", {"observations": ["a"], "seed": 1.5}),
    query("pq-key-with-nul", {"observations": ["\x00"]}),
    raw_json("pq-not-json", PQ, b"observations"),
    get("s-unknown-format", "/v1/domains/grid/snapshot", format="csv"),
    # --- the ledger
    get("l-zero-limit", LEDGER, limit=0),
    get("l-limit-too-large", LEDGER, limit=1001),
    get("l-negative-after", LEDGER, after=-1),
    get("l-huge-after", LEDGER, after=2**70),
    case("r-text-id", "DELETE", f"{LEDGER}/first"),
    case("r-huge-id", "DELETE", f"{LEDGER}/{2**70}"),
    case("r-unknown-id", "DELETE", f"{LEDGER}/12345", 404, "not_found"),
    case("r-unknown-domain", "DELETE", "/v1/domains/nope/contributions/1", 404, "not_found"),
    case("dd-unknown-domain", "DELETE", "/v1/domains/nope", 404, "not_found"),
    # --- routes
    case("unknown-route", "GET", "/v2/domains", 404, "not_found"),
    case("unknown-subroute", "POST", "/v1/domains/grid/policies", 404, "not_found", json={}),
    case("wrong-method", "PUT", "/v1/domains/grid", 405, "method_not_allowed", json=GOOD_DOMAIN),
]


def _seed(client: TestClient) -> None:
    """A domain "grid" with counts already in it, so an accidental write would show."""
    assert client.post("/v1/domains", json={"name": "grid", "actions": ACTIONS}).status_code == 201
    submitted = client.post(QF, json={"observations": ["a", "b"], "q": [[1, 0, 0, 0], [0, 2, 2, 0]]})
    assert submitted.status_code == 201


USER_TABLES = "SELECT tablename FROM pg_tables WHERE schemaname = 'public' AND tablename <> 'alembic_version'"


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def shared(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """One seeded store per database for every refused request of this module: since none
    of them may change anything, they can share it (and that is checked after each)."""
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path_factory.mktemp('bad-input') / 'store.sqlite'}"
    else:
        url = request.getfixturevalue("postgres_url")
        engine = create_engine(url)
        with engine.begin() as conn:
            tables = conn.execute(text(USER_TABLES)).scalars()
            conn.execute(text(f"TRUNCATE {', '.join(tables)} RESTART IDENTITY CASCADE"))
        engine.dispose()
    with TestClient(create_app(Settings(database_url=url))) as client:
        _seed(client)
        yield client


@pytest.fixture
def store(client: TestClient) -> TestClient:
    _seed(client)
    return client


def state(client: TestClient) -> tuple:
    """Everything a write could change, read under the API."""
    engine = client.app.state.engine  # type: ignore[attr-defined]
    with engine.connect() as conn:
        domains = conn.execute(text("SELECT name, version, pseudocount FROM domains ORDER BY name")).all()
        counts = conn.execute(
            text("SELECT domain_id, obs_key, action, count FROM counts ORDER BY 1, 2, 3")
        ).all()
        ledger = conn.execute(text("SELECT id, retracted_at FROM contributions ORDER BY id")).all()
    return [tuple(row) for row in domains], [tuple(row) for row in counts], [tuple(row) for row in ledger]


def assert_refused(response, status: int, error_type: str) -> None:
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith("application/json")
    body = response.json()
    assert set(body) == {"error"}
    assert set(body["error"]) == {"type", "message", "details"}
    assert body["error"]["type"] == error_type
    assert isinstance(body["error"]["message"], str) and body["error"]["message"]


@pytest.mark.parametrize("bad", CASES)
def test_bad_input_is_refused_and_changes_nothing(shared: TestClient, bad: Case) -> None:
    before = state(shared)
    response = shared.request(bad.method, bad.path, **bad.request)
    assert_refused(response, bad.status, bad.type)
    assert state(shared) == before


def test_schema_errors_say_where_the_problem_is(store: TestClient) -> None:
    response = store.post(QF, json={"observations": ["a"], "q": [[1, 0, "x", 0]]})
    assert_refused(response, 422, "invalid_input")
    [problem] = response.json()["error"]["details"]
    assert problem["loc"] == ["q", 0, 2]
    response = store.post("/v1/domains", json={"name": "x", "actions": ["a", "b"], "tie_policy": "random"})
    assert_refused(response, 422, "invalid_input")
    error = response.json()["error"]
    assert error["message"] == "the request body does not match the schema"  # as every write says it
    assert error["details"][0]["loc"] == ["tie_policy"]


@pytest.mark.parametrize("path", ["/v1/domains", "/v1/keys", QF])
def test_a_body_that_is_not_utf8_is_refused_as_invalid_input(store: TestClient, path: str) -> None:
    before = state(store)
    not_utf8 = b'\xff\xfe{"name": "x"}'
    response = store.post(path, content=not_utf8, headers={"Content-Type": "application/json"})
    assert_refused(response, 422, "invalid_input")
    assert state(store) == before


def test_a_bad_submission_in_an_idempotent_retry_is_not_recorded(store: TestClient) -> None:
    """A refused request does not claim its Idempotency-Key: the corrected retry goes through."""
    headers = {"Idempotency-Key": "retry-me"}
    assert_refused(
        store.post(QF, json={"observations": ["a"], "q": [[1, 0]]}, headers=headers), 422, "invalid_input"
    )
    accepted = store.post(QF, json={"observations": ["a"], "q": [[1, 0, 0, 0]]}, headers=headers)
    assert accepted.status_code == 201
    assert accepted.headers["Idempotent-Replayed"] == "false"


# --- the body limit ----------------------------------------------------------------------

LIMIT = 4096


@pytest.fixture
def small(database_url: str) -> Iterator[TestClient]:
    """The app with a 4 KiB body limit, and the "grid" domain with counts."""
    with TestClient(create_app(Settings(database_url=database_url, max_body_bytes=LIMIT))) as client:
        assert client.post("/v1/domains", json={"name": "grid", "actions": ACTIONS}).status_code == 201
        assert client.post(QF, json={"observations": ["a"], "q": [[1, 0, 0, 0]]}).status_code == 201
        yield client


def _big_q() -> dict[str, Any]:
    n = 200
    return {"observations": [f"obs-{i}" for i in range(n)], "q": [[1.0, 0.0, 0.0, 0.0]] * n}


class Chunked:
    """A body sent in pieces with no Content-Length, as a streaming client sends it."""

    def __init__(self, body: bytes) -> None:
        self.body = body

    def __iter__(self) -> Iterator[bytes]:
        for start in range(0, len(self.body), 1000):
            yield self.body[start : start + 1000]


BIG_Q_JSON = _big_q()
BIG_NPZ = npz(obs=np.array([f"obs-{i}" for i in range(300)]), q=np.random.default_rng(1).random((300, 4)))
OVER = [
    case("json-q-function", "POST", QF, 413, "payload_too_large", json=BIG_Q_JSON),
    case("npz-q-function", "POST", QF, 413, "payload_too_large", content=BIG_NPZ, headers=NPZ),
    case(
        "streamed-without-length", "POST", QF, 413, "payload_too_large", content=Chunked(BIG_NPZ), headers=NPZ
    ),
    case(
        "trajectories",
        "POST",
        TR,
        413,
        "payload_too_large",
        json={"trajectories": [[{"obs": f"obs-{i}", "action": "N"} for i in range(200)]]},
    ),
    case(
        "domain",
        "POST",
        "/v1/domains",
        413,
        "payload_too_large",
        json={**GOOD_DOMAIN, "description": "d" * 4096},
    ),
    case(
        "prior-query",
        "POST",
        "/v1/domains/grid/priors/query",
        413,
        "payload_too_large",
        json={"observations": [f"obs-{i}" for i in range(500)]},
    ),
    # compresses below the limit, but would unpack to far more than the server accepts
    case(
        "npz-bomb",
        "POST",
        QF,
        422,
        "invalid_input",
        content=npz(compressed=True, obs=np.array(["a"] * 20_000), q=np.zeros((20_000, 4))),
        headers=NPZ,
    ),
]


@pytest.mark.parametrize("bad", OVER)
def test_a_body_over_the_limit_is_refused_and_changes_nothing(small: TestClient, bad: Case) -> None:
    before = state(small)
    body = bad.request.get("content")
    if isinstance(body, bytes) and bad.status == 413:
        assert len(body) > LIMIT
    response = small.request(bad.method, bad.path, **bad.request)
    assert_refused(response, bad.status, bad.type)
    if bad.status == 413:
        assert response.json()["error"]["details"] == {"max_body_bytes": LIMIT}
    assert state(small) == before


def test_a_body_under_the_limit_is_accepted(small: TestClient) -> None:
    body = npz(obs=np.array([f"obs-{i}" for i in range(20)]), q=np.eye(20, 4))
    assert len(body) < LIMIT
    assert small.post(QF, content=body, headers=NPZ).status_code == 201
    assert small.post(QF, content=Chunked(body), headers=NPZ).status_code == 201
    assert small.get("/v1/domains/grid").json()["version"] == 3


def test_revoking_a_prefix_no_key_can_have_is_a_404_on_every_database(
    client: TestClient, engine: Engine
) -> None:
    """A NUL in the prefix reached PostgreSQL, which refuses it in text: a 500."""
    secret, _ = api_keys.create(engine, "admin")
    admin = {"Authorization": f"Bearer {secret}"}
    for prefix in ("%00", "ab%00cdef", "x" * 300):
        answer = client.delete(f"/v1/keys/{prefix}", headers=admin)
        assert answer.status_code == 404 and answer.json()["error"]["type"] == "not_found"
    assert len(client.get("/v1/keys", headers=admin).json()["keys"]) == 1


# Client mistakes that used to be 500s.


@pytest.fixture
def http(client: TestClient) -> TestClient:
    assert (
        client.post(
            "/v1/domains", json={"name": "maze", "actions": list("NSEW"), "pseudocount": 1.0}
        ).status_code
        == 201
    )
    return client


def _state(http: TestClient) -> Any:
    return [(d["name"], d["version"], d["n_observations"]) for d in http.get("/v1/domains").json()["domains"]]


def _refused(http: TestClient, method: str, path: str, **kwargs: Any) -> dict[str, Any]:
    before = _state(http)
    response = http.request(method, path, **kwargs)
    assert 400 <= response.status_code < 500, response.text
    error = response.json()["error"]
    assert set(error) == {"type", "message", "details"} and error["message"]
    assert _state(http) == before
    assert all(check.ok for check in check_all(http.app.state.engine))  # type: ignore[attr-defined]
    return error


def _raw_json(payload: str) -> dict[str, Any]:
    """Python's json writes a lone surrogate as the escape "\\ud800", as a careless client would."""
    return {"content": payload.encode(), "headers": JSON}


LONE = "a\ud800b"
PAST_UNICODE = np.array([[0x61, 0x110000]], dtype=np.uint32).view("<U2").reshape(1)


@pytest.mark.parametrize(
    ("method", "path", "kwargs"),
    [
        ("POST", MAZE_QF, _raw_json(json.dumps({"observations": [LONE], "q": [[1, 0, 0, 0]]}))),
        ("POST", "/v1/domains/maze/priors/query", _raw_json(json.dumps({"observations": [LONE]}))),
        (
            "POST",
            "/v1/domains/maze/trajectories",
            _raw_json(json.dumps({"trajectories": [[{"obs": LONE, "action": 0}]]})),
        ),
        ("POST", "/v1/domains", _raw_json(json.dumps({"name": "x", "actions": [LONE, "b"]}))),
        ("POST", MAZE_QF, {"content": npz(obs=np.array([LONE]), q=np.ones((1, 4))), "headers": NPZ}),
        ("POST", MAZE_QF, {"content": npz(obs=PAST_UNICODE, q=np.ones((1, 4))), "headers": NPZ}),
    ],
    ids=["q-json", "priors-query", "trajectories", "action-name", "npz-surrogate", "npz-past-U+10FFFF"],
)
def test_keys_that_are_not_unicode_are_422(http: TestClient, method: str, path: str, kwargs: dict) -> None:
    assert _refused(http, method, path, **kwargs)["type"] == "invalid_input"


@pytest.mark.parametrize(
    ("method", "path", "kwargs"),
    [
        ("POST", MAZE_QF, {"json": {"observations": ["k"], "q": [[1, 0, 0, 0]], "label": "a\x00b"}}),
        (
            "POST",
            MAZE_QF,
            {
                "content": npz(obs=np.array(["k"]), q=np.ones((1, 4))),
                "headers": NPZ,
                "params": {"label": "a\x00"},
            },
        ),
        (
            "POST",
            "/v1/domains/maze/trajectories",
            {"json": {"trajectories": [[{"obs": "k", "action": 0}]], "label": "\x00"}},
        ),
        ("POST", "/v1/domains", {"json": {"name": "x", "actions": ["a", "b"], "description": "a\x00b"}}),
        ("POST", "/v1/domains", {"json": {"name": "x", "actions": ["a\x00", "b"]}}),
        ("POST", "/v1/keys", {"json": {"role": "reader", "label": "a\x00b"}}),
    ],
    ids=["q-label", "npz-label", "trajectory-label", "description", "action-name", "key-label"],
)
def test_a_nul_in_stored_text_is_422(http: TestClient, method: str, path: str, kwargs: dict) -> None:
    _refused(http, method, path, **kwargs)
    assert http.get("/v1/keys").json()["keys"] == []


def _zip(members: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        (_zip({"q.npy": _npy(np.ones((1, 4))), "obs.txt": b"k\n"}), ".npy"),
        (_zip({"q.npy": _npy(np.ones((1, 4))), "obs.npy": b"not an array"}), "npz"),
        (npz(obs=np.array(["k"]), q=np.array([[b"1", b"0", b"0", b"0"]])), "`q`"),
        (npz(obs=np.array(["k"]), q=np.ones((1, 4), dtype=np.complex128)), "`q`"),
        (npz(obs=np.array([["k"]]), q=np.ones((1, 4))), "`obs`"),
        (npz(keys=np.array(["k"]), obs_index=np.array([0.0]), q=np.ones((1, 4))), "`obs_index`"),
        (npz(obs=np.array(["k"]), q=np.ones((1, 5))), "4 values"),
    ],
    ids=["not-npy", "broken-npy", "string-q", "complex-q", "2d-keys", "float-index", "wrong-width"],
)
def test_npz_members_are_judged_by_their_headers(http: TestClient, body: bytes, fragment: str) -> None:
    error = _refused(http, "POST", MAZE_QF, content=body, headers=NPZ)
    assert fragment in error["message"]


def _big_trajectory_body(steps: int, bad_step: dict[str, Any] | None = None) -> bytes:
    trajectory = [{"obs": f"k{i % 48}", "action": i % 4} for i in range(steps)]
    if bad_step is not None:
        trajectory[steps - 3] = bad_step
    return json.dumps({"trajectories": [[{"obs": "a", "action": 0}], trajectory], "mode": "visits"}).encode()


def test_a_big_trajectory_body_is_validated_by_the_same_rules(http: TestClient) -> None:
    """Past 1 MiB the steps are validated a slice at a time; the rules and counts are the same."""
    steps = 60_000
    accepted = http.post("/v1/domains/maze/trajectories", content=_big_trajectory_body(steps), headers=JSON)
    assert accepted.status_code == 201 and accepted.json()["n_rows"] == steps + 1
    alpha = http.get("/v1/domains/maze/priors", params={"obs": "k0", "mode": "alpha"}).json()["priors"][0]
    assert alpha == [1 + steps / 48, 1.0, 1.0, 1.0]  # k0 only ever takes action 0
    for bad in (
        {"obs": "k", "action": True},
        {"obs": "k", "action": 1, "reward": 1},
        {"obs": 3, "action": 1},
    ):
        error = _refused(
            http,
            "POST",
            "/v1/domains/maze/trajectories",
            content=_big_trajectory_body(steps, bad),
            headers=JSON,
        )
        assert error["details"][0]["loc"][:3] == ["trajectories", 1, steps - 3]
