"""Client mistakes that used to be 500s: each is a 4xx in the one error shape, on both databases,
and an npz is judged by its headers before it is unpacked."""

import io
import json
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from priorstore.ops.verify import check_all

from ..support import Server, rss_kib

Q = "/v1/domains/maze/q-functions"
NPZ = {"Content-Type": "application/x-npz"}
JSON = {"Content-Type": "application/json"}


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


def _npz(**arrays: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _raw_json(payload: str) -> dict[str, Any]:
    """Python's json writes a lone surrogate as the escape "\\ud800", as a careless client would."""
    return {"content": payload.encode(), "headers": JSON}


LONE = "a\ud800b"
PAST_UNICODE = np.array([[0x61, 0x110000]], dtype=np.uint32).view("<U2").reshape(1)


@pytest.mark.parametrize(
    ("method", "path", "kwargs"),
    [
        ("POST", Q, _raw_json(json.dumps({"observations": [LONE], "q": [[1, 0, 0, 0]]}))),
        ("POST", "/v1/domains/maze/priors/query", _raw_json(json.dumps({"observations": [LONE]}))),
        (
            "POST",
            "/v1/domains/maze/trajectories",
            _raw_json(json.dumps({"trajectories": [[{"obs": LONE, "action": 0}]]})),
        ),
        ("POST", "/v1/domains", _raw_json(json.dumps({"name": "x", "actions": [LONE, "b"]}))),
        ("POST", Q, {"content": _npz(obs=np.array([LONE]), q=np.ones((1, 4))), "headers": NPZ}),
        ("POST", Q, {"content": _npz(obs=PAST_UNICODE, q=np.ones((1, 4))), "headers": NPZ}),
    ],
    ids=["q-json", "priors-query", "trajectories", "action-name", "npz-surrogate", "npz-past-U+10FFFF"],
)
def test_keys_that_are_not_unicode_are_422(http: TestClient, method: str, path: str, kwargs: dict) -> None:
    assert _refused(http, method, path, **kwargs)["type"] == "invalid_input"


@pytest.mark.parametrize(
    ("method", "path", "kwargs"),
    [
        ("POST", Q, {"json": {"observations": ["k"], "q": [[1, 0, 0, 0]], "label": "a\x00b"}}),
        (
            "POST",
            Q,
            {
                "content": _npz(obs=np.array(["k"]), q=np.ones((1, 4))),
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
        (_npz(obs=np.array(["k"]), q=np.array([[b"1", b"0", b"0", b"0"]])), "`q`"),
        (_npz(obs=np.array(["k"]), q=np.ones((1, 4), dtype=np.complex128)), "`q`"),
        (_npz(obs=np.array([["k"]]), q=np.ones((1, 4))), "`obs`"),
        (_npz(keys=np.array(["k"]), obs_index=np.array([0.0]), q=np.ones((1, 4))), "`obs_index`"),
        (_npz(obs=np.array(["k"]), q=np.ones((1, 5))), "4 values"),
    ],
    ids=["not-npy", "broken-npy", "string-q", "complex-q", "2d-keys", "float-index", "wrong-width"],
)
def test_npz_members_are_judged_by_their_headers(http: TestClient, body: bytes, fragment: str) -> None:
    error = _refused(http, "POST", Q, content=body, headers=NPZ)
    assert fragment in error["message"]


def _bomb(rows: int, columns: int = 4) -> bytes:
    """A small npz whose `q` is a uint8 array of rows x columns zeros: it deflates ~1000x."""
    buffer = io.BytesIO()
    header = {"descr": "|u1", "fortran_order": False, "shape": (rows, columns)}
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        with archive.open("obs.npy", "w") as entry:
            np.lib.format.write_array(entry, np.array(["k"]))
        with archive.open("q.npy", "w", force_zip64=True) as entry:
            np.lib.format.write_array_header_1_0(entry, header)
            zeros = bytes(1 << 20)
            for _ in range(rows * columns >> 20):
                entry.write(zeros)
    return buffer.getvalue()


@pytest.fixture
def server(tmp_path: Path) -> Iterator[Server]:
    running = Server(f"sqlite:///{tmp_path / 'store.sqlite'}", tmp_path / "server.log")
    try:
        yield running
    finally:
        running.stop()


def test_an_npz_bomb_is_refused_before_it_is_unpacked(server: Server) -> None:
    """A 256 MiB uint8 `q` in a body of ~260 KiB: refused on its header, RSS barely moves."""
    bomb = _bomb(64 << 20)
    assert len(bomb) < 1 << 20
    with httpx.Client(base_url=server.base_url, timeout=60) as http:
        assert (
            http.post(
                "/v1/domains", json={"name": "maze", "actions": list("NSEW"), "pseudocount": 1.0}
            ).status_code
            == 201
        )
        http.post(Q, json={"observations": ["warm"], "q": [[1, 0, 0, 0]]})
        before = rss_kib(server.process.pid)
        response = http.post(Q, content=bomb, headers=NPZ)
        grown = rss_kib(server.process.pid) - before
        assert response.status_code == 422 and response.json()["error"]["type"] == "invalid_input"
        assert grown < 16 * 1024, f"the server grew by {grown} KiB"
        assert http.get("/v1/domains/maze").json()["version"] == 1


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
