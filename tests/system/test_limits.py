"""Limits and strictness: each refusal is a clear 4xx in the one error shape, and changes nothing.

One app runs with every limit set small (body bytes, rows per submission, key length, actions
per domain); a request just inside each limit is accepted, one just past it is refused.
"""

import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.settings import Settings

from ..support import Server

DOMAIN = "maze"
MAX_BODY = 20_000
MAX_ROWS = 10
MAX_KEY = 8
MAX_ACTIONS = 4
Q = f"/v1/domains/{DOMAIN}/q-functions"
T = f"/v1/domains/{DOMAIN}/trajectories"
NPZ = {"Content-Type": "application/x-npz"}
JSON = {"Content-Type": "application/json"}


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(
        database_url=f"sqlite:///{tmp_path_factory.mktemp('limits') / 'store.sqlite'}",
        max_body_bytes=MAX_BODY,
        max_rows_per_submission=MAX_ROWS,
        max_key_length=MAX_KEY,
        max_actions=MAX_ACTIONS,
        access_log=False,
    )
    with TestClient(create_app(settings)) as http:
        assert http.post("/v1/domains", json={"name": DOMAIN, "actions": list("NSEW")}).status_code == 201
        yield http


def state(http: TestClient) -> tuple[Any, ...]:
    domain = http.get(f"/v1/domains/{DOMAIN}").json()
    names = [d["name"] for d in http.get("/v1/domains").json()["domains"]]
    return domain["version"], domain["n_contributions"], domain["n_observations"], names


def refused(http: TestClient, status: int, error_type: str, method: str, path: str, **kwargs: Any) -> dict:
    """Send a request that must be refused; check the status, the error shape, and no change."""
    before = state(http)
    response = http.request(method, path, **kwargs)
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"} and set(body["error"]) == {"type", "message", "details"}
    assert body["error"]["type"] == error_type and body["error"]["message"]
    assert state(http) == before
    return body["error"]


def q_body(rows: int, key: str = "k") -> dict:
    return {"observations": [f"{key}{i % 3}"[:MAX_KEY] for i in range(rows)], "q": [[1, 0, 0, 0]] * rows}


def npz(**arrays: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


# Body size.


@pytest.mark.parametrize(
    ("path", "payload"),
    [
        (Q, {"observations": ["k"], "q": [[1, 0, 0, 0]], "label": "x" * 256, "pad": "y" * MAX_BODY}),
        (T, {"trajectories": [[{"obs": "k", "action": 0}]], "label": "x" * MAX_BODY}),
        ("/v1/domains", {"name": "big", "actions": ["a", "b"], "description": "x" * MAX_BODY}),
        (f"/v1/domains/{DOMAIN}/priors/query", {"observations": ["k"] * MAX_BODY}),
        ("/v1/keys", {"role": "reader", "label": "x" * MAX_BODY}),
        ("/v1/import", {"format": "x" * MAX_BODY}),
    ],
    ids=["q-functions", "trajectories", "domains", "priors-query", "keys", "import"],
)
def test_a_body_past_the_limit_is_413(client: TestClient, path: str, payload: dict) -> None:
    error = refused(client, 413, "payload_too_large", "POST", path, json=payload)
    assert error["details"] == {"max_body_bytes": MAX_BODY}


def test_a_streamed_body_without_length_is_cut_off_at_the_limit(client: TestClient) -> None:
    chunks = [b'{"observations": ["k"], "q": [[1, 0, 0, 0]], "label": "'] + [b"x" * 1000] * 30 + [b'"}']
    refused(
        client,
        413,
        "payload_too_large",
        "POST",
        Q,
        content=iter(chunks),
        headers=JSON,
    )


def test_an_npz_body_past_the_limit_is_413(client: TestClient) -> None:
    body = npz(obs=np.array([f"k{i % 3}" for i in range(2000)]), q=np.ones((2000, 4)))
    assert len(body) > MAX_BODY
    refused(
        client,
        413,
        "payload_too_large",
        "POST",
        Q,
        content=body,
        headers=NPZ,
    )


def test_the_body_limit_defaults_to_64_mib_and_is_configurable(monkeypatch: pytest.MonkeyPatch) -> None:
    assert Settings().max_body_bytes == 64 * 1024 * 1024
    monkeypatch.setenv("MAX_BODY_BYTES", "1234")
    monkeypatch.setenv("MAX_ROWS_PER_SUBMISSION", "5")
    assert (Settings().max_body_bytes, Settings().max_rows_per_submission) == (1234, 5)


def test_a_real_server_answers_413_not_a_reset(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MAX_BODY_BYTES", str(MAX_BODY))
    server = Server(f"sqlite:///{tmp_path / 'store.sqlite'}", tmp_path / "server.log")
    try:
        with httpx.Client(base_url=server.base_url) as http:
            assert http.post("/v1/domains", json={"name": DOMAIN, "actions": list("NSEW")}).status_code == 201
            big = http.post(Q, json={"observations": ["k"] * 5000, "q": [[1, 0, 0, 0]] * 5000})
            assert big.status_code == 413 and big.json()["error"]["type"] == "payload_too_large"
            assert http.post(Q, json=q_body(3)).status_code == 201  # the server is fine afterwards
            assert http.get(f"/v1/domains/{DOMAIN}").json()["version"] == 1
    finally:
        server.stop()


# Rows per submission, key length, actions per domain: at the limit accepted, past it refused.


def test_rows_per_submission(client: TestClient) -> None:
    refused(client, 422, "invalid_input", "POST", Q, json=q_body(MAX_ROWS + 1))
    steps = [{"obs": "k", "action": 0}] * (MAX_ROWS + 1)
    refused(client, 422, "invalid_input", "POST", T, json={"trajectories": [steps]})
    over = npz(obs=np.array(["k"] * (MAX_ROWS + 1)), q=np.ones((MAX_ROWS + 1, 4)))
    refused(client, 422, "invalid_input", "POST", Q, content=over, headers=NPZ)
    before = state(client)[0]
    assert client.post(Q, json=q_body(MAX_ROWS)).status_code == 201
    assert client.post(T, json={"trajectories": [steps[:MAX_ROWS]]}).status_code == 201
    assert state(client)[0] == before + 2


def test_observation_key_length(client: TestClient) -> None:
    long_key = "k" * (MAX_KEY + 1)
    refused(client, 422, "invalid_input", "POST", Q, json={"observations": [long_key], "q": [[1, 0, 0, 0]]})
    refused(
        client, 422, "invalid_input", "POST", T, json={"trajectories": [[{"obs": long_key, "action": 0}]]}
    )
    body = npz(obs=np.array([long_key]), q=np.ones((1, 4)))
    refused(client, 422, "invalid_input", "POST", Q, content=body, headers=NPZ)
    refused(client, 422, "invalid_input", "GET", f"/v1/domains/{DOMAIN}/priors", params={"obs": long_key})
    query = {"observations": [long_key]}
    refused(client, 422, "invalid_input", "POST", f"/v1/domains/{DOMAIN}/priors/query", json=query)
    refused(client, 422, "invalid_input", "POST", Q, json={"observations": [""], "q": [[1, 0, 0, 0]]})
    assert client.post(Q, json={"observations": ["k" * MAX_KEY], "q": [[1, 0, 0, 0]]}).status_code == 201


def test_actions_per_domain(client: TestClient) -> None:
    too_many = [f"a{i}" for i in range(MAX_ACTIONS + 1)]
    refused(client, 422, "invalid_input", "POST", "/v1/domains", json={"name": "wide", "actions": too_many})
    created = client.post("/v1/domains", json={"name": "widest", "actions": too_many[:MAX_ACTIONS]})
    assert created.status_code == 201
    assert client.delete("/v1/domains/widest").status_code == 204


# Unknown fields and strict types.


@pytest.mark.parametrize(
    ("path", "payload"),
    [
        ("/v1/domains", {"name": "x", "actions": ["a", "b"], "colour": "red"}),
        (Q, {"observations": ["k"], "q": [[1, 0, 0, 0]], "wieght": 2.0}),
        (T, {"trajectories": [[{"obs": "k", "action": 0, "reward": 1}]]}),
        (T, {"trajectories": [[{"obs": "k", "action": 0}]], "mode": "presence", "extra": None}),
        (f"/v1/domains/{DOMAIN}/priors/query", {"observations": ["k"], "mode": "mean", "limit": 3}),
        ("/v1/keys", {"role": "reader", "admin": True}),
    ],
    ids=["domain", "q-function", "trajectory-step", "trajectories", "priors-query", "key"],
)
def test_unknown_fields_are_refused(client: TestClient, path: str, payload: dict) -> None:
    refused(client, 422, "invalid_input", "POST", path, json=payload)


@pytest.mark.parametrize(
    ("path", "payload"),
    [
        (Q, {"observations": ["k"], "q": [[True, False, False, False]]}),
        (Q, {"observations": ["k"], "q": [[1, 0, 0, 0]], "weight": True}),
        (Q, {"observations": ["k"], "q": [[1, 0, 0, 0]], "weight": "2"}),
        (Q, {"keys": ["k"], "obs_index": [False], "q": [[1, 0, 0, 0]]}),
        (Q, {"observations": [1], "q": [[1, 0, 0, 0]]}),
        (Q, {"observations": ["k"], "q": [["1", "0", "0", "0"]]}),
        (T, {"trajectories": [[{"obs": "k", "action": True}]]}),
        (T, {"trajectories": [[{"obs": "k", "action": 0}]], "weight": False}),
        ("/v1/domains", {"name": "x", "actions": ["a", "b"], "pseudocount": True}),
        ("/v1/domains", {"name": "x", "actions": ["a", "b"], "pseudocount": "1.0"}),
        (f"/v1/domains/{DOMAIN}/priors/query", {"observations": ["k"], "seed": True}),
        (f"/v1/domains/{DOMAIN}/priors/query", {"observations": ["k"], "seed": 1.5}),
    ],
    ids=[
        "q-bools",
        "weight-bool",
        "weight-string",
        "obs_index-bool",
        "observation-number",
        "q-strings",
        "action-bool",
        "trajectory-weight-bool",
        "pseudocount-bool",
        "pseudocount-string",
        "seed-bool",
        "seed-float",
    ],
)
def test_types_are_strict(client: TestClient, path: str, payload: dict) -> None:
    refused(client, 422, "invalid_input", "POST", path, json=payload)


def test_query_string_numbers_are_strict_too(client: TestClient) -> None:
    refused(
        client,
        422,
        "invalid_input",
        "POST",
        Q,
        params={"weight": "true"},
        content=npz(obs=np.array(["k"]), q=np.ones((1, 4))),
        headers=NPZ,
    )
    refused(
        client,
        422,
        "invalid_input",
        "GET",
        f"/v1/domains/{DOMAIN}/priors",
        params={"obs": "k", "seed": "yes"},
    )
