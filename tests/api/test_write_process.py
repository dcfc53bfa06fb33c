"""Big writes are counted by the write process: the same counts, refusals, replays and metrics
as the same contributions written in the server's own process, on SQLite and PostgreSQL."""

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from priorstore.api import write_process
from priorstore.api.write_process import CHILD_BODY_BYTES

ACTIONS = ["N", "S", "E", "W"]
JSON = {"Content-Type": "application/json"}
NPZ = {"Content-Type": "application/x-npz"}


def _npz(**arrays: Any) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _alpha(client: TestClient, domain: str) -> dict[str, list[float]]:
    snapshot = client.get(f"/v1/domains/{domain}/snapshot", params={"format": "json"}).json()
    return dict(zip(snapshot["observations"], snapshot["alpha"], strict=True))


def _state(client: TestClient, domain: str) -> tuple[int, int, dict[str, list[float]]]:
    ledger = client.get(f"/v1/domains/{domain}/contributions").json()["contributions"]
    return client.get(f"/v1/domains/{domain}").json()["version"], len(ledger), _alpha(client, domain)


def _metric(client: TestClient, name: str, **labels: str) -> float:
    wanted = ",".join(f'{k}="{v}"' for k, v in labels.items())
    for line in client.get("/metrics").text.splitlines():
        if line.startswith(f"{name}{{{wanted}}} " if labels else f"{name} "):
            return float(line.rsplit(" ", 1)[1])
    return 0.0


def _q_function(rows: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    keys = np.array([f"k{i}" for i in rng.integers(0, 500, rows)])
    q = rng.integers(0, 3, size=(rows, 4)).astype(np.float64)  # ties, so the tie policy matters
    return keys, q


def test_a_big_q_function_counts_as_the_same_rows_sent_small(client: TestClient) -> None:
    rows = 20_000
    keys, q = _q_function(rows)
    body = _npz(obs=keys, q=q)
    assert len(body) > CHILD_BODY_BYTES
    for name in ("big", "small"):
        assert client.post("/v1/domains", json={"name": name, "actions": ACTIONS}).status_code == 201
    rows_before = _metric(client, "priorstore_rows_ingested_total")
    applied_before = _metric(client, "priorstore_contributions_applied_total", kind="q_function")

    big = client.post("/v1/domains/big/q-functions", content=body, headers=NPZ)
    assert big.status_code == 201, big.text
    assert big.json()["n_rows"] == rows
    for start in range(0, rows, 2_000):  # each part well under the write process's threshold
        part = _npz(obs=keys[start : start + 2_000], q=q[start : start + 2_000])
        assert client.post("/v1/domains/small/q-functions", content=part, headers=NPZ).status_code == 201

    big_alpha, small_alpha = _alpha(client, "big"), _alpha(client, "small")
    assert big_alpha.keys() == small_alpha.keys()
    for key, alpha in big_alpha.items():
        np.testing.assert_allclose(alpha, small_alpha[key], rtol=1e-12)
    assert _metric(client, "priorstore_rows_ingested_total") - rows_before == 2 * rows
    assert _metric(client, "priorstore_contributions_applied_total", kind="q_function") - applied_before == 11


def _trajectories(steps: int, bad: dict[str, Any] | None = None) -> bytes:
    rng = np.random.default_rng(4)
    trajectory: list[dict[str, Any]] = [
        {"obs": f"s{o}", "action": int(a)}
        for o, a in zip(rng.integers(0, 300, steps), rng.integers(0, 4, steps), strict=True)
    ]
    trajectory.append({"obs": "end", "action": None})
    if bad is not None:
        trajectory[steps // 2] = bad
    return json.dumps({"trajectories": [trajectory, trajectory[:100]], "mode": "visits"}).encode()


def test_a_big_trajectory_counts_every_step_once_and_a_retry_replays(client: TestClient) -> None:
    steps = 30_000
    body = _trajectories(steps)
    assert len(body) > CHILD_BODY_BYTES
    created = client.post("/v1/domains", json={"name": "walks", "actions": ACTIONS, "pseudocount": 1.0})
    assert created.status_code == 201
    key = {"Idempotency-Key": "walk-1", **JSON}

    first = client.post("/v1/domains/walks/trajectories", content=body, headers=key)
    assert first.status_code == 201, first.text
    retry = client.post("/v1/domains/walks/trajectories", content=body, headers=key)
    assert retry.status_code == 201 and retry.headers["Idempotent-Replayed"] == "true"
    assert retry.json() == first.json()

    payload = json.loads(body)
    expected: dict[str, np.ndarray] = {}
    for trajectory in payload["trajectories"]:
        for step in trajectory:
            if step["action"] is not None:
                expected.setdefault(step["obs"], np.ones(4))[step["action"]] += 1
    version, n_contributions, alpha = _state(client, "walks")
    assert (version, n_contributions) == (1, 1)
    assert alpha.keys() == expected.keys()
    for obs, counts in expected.items():
        assert alpha[obs] == counts.tolist()


def test_a_bad_big_body_is_refused_and_changes_nothing(client: TestClient) -> None:
    assert client.post("/v1/domains", json={"name": "maze", "actions": ACTIONS}).status_code == 201
    assert (
        client.post(
            "/v1/domains/maze/q-functions", json={"observations": ["a"], "q": [[1, 0, 0, 0]]}
        ).status_code
        == 201
    )
    before = _state(client, "maze")
    keys, q = _q_function(20_000)
    q[7, 2] = np.nan
    bodies = [
        ("/v1/domains/maze/q-functions", _npz(obs=keys, q=q), NPZ, "finite"),
        ("/v1/domains/maze/trajectories", _trajectories(30_000, {"obs": "x", "action": "up"}), JSON, "up"),
        ("/v1/domains/nowhere/trajectories", _trajectories(30_000), JSON, "nowhere"),
    ]
    for path, body, headers, fragment in bodies:
        assert len(body) > CHILD_BODY_BYTES
        refused = client.post(path, content=body, headers=headers)
        assert 400 <= refused.status_code < 500, refused.text
        error = refused.json()["error"]
        assert set(error) == {"type", "message", "details"} and fragment in json.dumps(error)
    assert _state(client, "maze") == before


def test_a_big_body_leaves_no_file_behind_whether_it_is_counted_or_refused(
    client: TestClient, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A big body goes to the write process as a file in memory; the file goes when the write
    ends, whether it was counted or refused (by the child, or by the route before any file)."""
    bodies = tmp_path / "bodies"
    bodies.mkdir()
    monkeypatch.setattr(write_process, "BODY_FOLDER", str(bodies))
    assert client.post("/v1/domains", json={"name": "maze", "actions": ACTIONS}).status_code == 201
    keys, q = _q_function(20_000)
    body = _npz(obs=keys, q=q)
    assert len(body) > CHILD_BODY_BYTES
    written = client.post("/v1/domains/maze/q-functions", content=body, headers=NPZ)
    assert written.status_code == 201 and written.json()["n_rows"] == 20_000
    assert client.post("/v1/domains/nowhere/q-functions", content=body, headers=NPZ).status_code == 404
    csv = {"Content-Type": "text/csv"}
    assert client.post("/v1/domains/maze/q-functions", content=body, headers=csv).status_code == 415
    assert list(bodies.iterdir()) == []
    assert client.get("/v1/domains/maze").json()["version"] == 1
