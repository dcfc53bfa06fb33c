"""Contribution tags: stored, returned, filterable, carried by export and import, and limited."""

import io
import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text
from typer.testing import CliRunner

from priorstore.app import create_app
from priorstore.ops.cli import app as cli
from priorstore.settings import Settings

ACTIONS = ["N", "S", "E", "W"]
Q = "/v1/domains/grid/q-functions"


@pytest.fixture
def grid(client):
    assert client.post("/v1/domains", json={"name": "grid", "actions": ACTIONS}).status_code == 201
    return client


def submit(client, tags=None, obs="x"):
    body = {"observations": [obs], "q": [[1, 0, 0, 0]], **({"tags": tags} if tags is not None else {})}
    response = client.post(Q, json=body)
    assert response.status_code == 201, response.text
    return response.json()


def npz(obs: str = "x") -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, obs=np.array([obs]), q=np.array([[0.0, 1.0, 0.0, 0.0]]))
    return buffer.getvalue()


def listed(client, **params):
    response = client.get("/v1/domains/grid/contributions", params=params)
    assert response.status_code == 200, response.text
    return response.json()["contributions"]


def test_tags_are_stored_returned_and_listed(grid):
    tags = {"task": "17", "encoder": "occ8.v1", "run": "s0-abc"}
    written = submit(grid, tags)
    assert written["tags"] == tags
    untagged = submit(grid)
    assert untagged["tags"] == {}
    trajectory = grid.post(
        "/v1/domains/grid/trajectories",
        json={"trajectories": [[{"obs": "x", "action": "N"}]], "tags": {"task": "18"}},
    )
    assert trajectory.status_code == 201 and trajectory.json()["tags"] == {"task": "18"}
    assert [c["tags"] for c in listed(grid)] == [tags, {}, {"task": "18"}]
    assert grid.delete(f"/v1/domains/grid/contributions/{written['id']}").json()["tags"] == tags


def test_npz_submissions_take_tags_in_the_query_string(grid):
    response = grid.post(
        Q,
        content=npz(),
        headers={"content-type": "application/x-npz"},
        params={"tag": ["task:3", "note:a:b c"]},
    )
    assert response.status_code == 201, response.text
    assert response.json()["tags"] == {"task": "3", "note": "a:b c"}  # the value keeps later colons


def test_an_idempotent_retry_with_other_tags_is_refused(grid):
    headers = {"content-type": "application/x-npz", "Idempotency-Key": "k1"}
    first = grid.post(Q, content=npz(), headers=headers, params={"tag": "task:1"})
    again = grid.post(Q, content=npz(), headers=headers, params={"tag": "task:1"})
    other = grid.post(Q, content=npz(), headers=headers, params={"tag": "task:2"})
    assert first.status_code == 201 and again.headers["Idempotent-Replayed"] == "true"
    assert other.status_code == 422 and other.json()["error"]["type"] == "idempotency_key_reused"


def test_the_ledger_filters_by_tag(grid):
    a = submit(grid, {"task": "1", "run": "r1"})
    b = submit(grid, {"task": "2", "run": "r1"})
    submit(grid, {"task": "1", "run": "r2"})
    assert [c["id"] for c in listed(grid, tag="run:r1")] == [a["id"], b["id"]]
    assert [c["id"] for c in listed(grid, tag=["run:r1", "task:1"])] == [a["id"]]
    assert listed(grid, tag="task:9") == []
    page = grid.get("/v1/domains/grid/contributions", params={"tag": "run:r1", "limit": 1}).json()
    assert [c["id"] for c in page["contributions"]] == [a["id"]] and page["next_after"] == a["id"]
    rest = listed(grid, tag="run:r1", after=page["next_after"])
    assert [c["id"] for c in rest] == [b["id"]]


@pytest.mark.parametrize(
    "tags",
    [
        pytest.param({f"k{i}": "v" for i in range(17)}, id="too-many"),
        pytest.param({"a:b": "v"}, id="colon-in-key"),
        pytest.param({"": "v"}, id="empty-key"),
        pytest.param({"k" * 65: "v"}, id="long-key"),
        pytest.param({"k": ""}, id="empty-value"),
        pytest.param({"k": "v" * 257}, id="long-value"),
        pytest.param({"k": "a\x00b"}, id="nul-in-value"),
        pytest.param({"k": 3}, id="not-a-string"),
        pytest.param(["k", "v"], id="not-a-map"),
    ],
)
def test_bad_tags_are_a_422_and_change_nothing(grid, tags):
    response = grid.post(Q, json={"observations": ["x"], "q": [[1, 0, 0, 0]], "tags": tags})
    assert response.status_code == 422, response.text
    assert set(response.json()["error"]) == {"type", "message", "details"}
    assert grid.get("/v1/domains/grid").json()["version"] == 0


@pytest.mark.parametrize(
    "params",
    [
        pytest.param({"tag": "nocolon"}, id="no-colon"),
        pytest.param({"tag": ["task:1", "task:2"]}, id="repeated-key"),
        pytest.param({"tag": [f"k{i}:v" for i in range(17)]}, id="too-many"),
        pytest.param({"tag": ":v"}, id="empty-key"),
        pytest.param({"tag": "task:v\n"}, id="newline-after-value"),  # Python's `$` let it by
        pytest.param({"tag": "task\n:v"}, id="newline-after-key"),
    ],
)
def test_bad_npz_tags_are_a_422_and_change_nothing(grid, params):
    response = grid.post(Q, content=npz(), headers={"content-type": "application/x-npz"}, params=params)
    assert response.status_code == 422, response.text
    assert response.json()["error"]["type"] == "invalid_input"
    assert grid.get("/v1/domains/grid").json()["version"] == 0


def test_query_tags_with_a_json_body_are_refused(grid):
    response = grid.post(Q, json={"observations": ["x"], "q": [[1, 0, 0, 0]]}, params={"tag": "task:1"})
    assert response.status_code == 422
    assert "in the body" in response.json()["error"]["message"]


@pytest.mark.parametrize("term", ["nocolon", "bad key:v", "k:"])
def test_a_bad_ledger_filter_is_a_422(grid, term):
    response = grid.get("/v1/domains/grid/contributions", params={"tag": term})
    assert response.status_code == 422 and response.json()["error"]["type"] == "invalid_input"


def test_export_and_import_carry_tags(grid, tmp_path):
    submit(grid, {"task": "1"})
    submit(grid, {"task": "2"}, obs="y")
    document = grid.get("/v1/domains/grid/export").json()
    assert [c["tags"] for c in document["contributions"]] == [{"task": "1"}, {"task": "2"}]
    with TestClient(create_app(Settings(database_url=f"sqlite:///{tmp_path / 'other.sqlite'}"))) as other:
        assert other.post("/v1/import", content=json.dumps(document)).status_code in (200, 201)
        ledger = other.get("/v1/domains/grid/contributions", params={"tag": "task:2"}).json()
        assert [c["tags"] for c in ledger["contributions"]] == [{"task": "2"}]


def test_an_export_written_before_tags_imports_untagged(grid, tmp_path):
    submit(grid, {"task": "1"})
    document = grid.get("/v1/domains/grid/export").json()
    for contribution in document["contributions"]:
        del contribution["tags"]
    with TestClient(create_app(Settings(database_url=f"sqlite:///{tmp_path / 'old.sqlite'}"))) as other:
        assert other.post("/v1/import", content=json.dumps(document)).status_code in (200, 201)
        assert other.get("/v1/domains/grid/contributions").json()["contributions"][0]["tags"] == {}


def test_tag_keys_with_dots_dashes_and_slashes_filter_exactly(grid):
    odd = submit(grid, {"run.id/x-1": "v"})
    submit(grid, {"run": "v"})
    assert [c["id"] for c in listed(grid, tag="run.id/x-1:v")] == [odd["id"]]


def test_an_import_with_bad_tags_is_a_422_and_creates_nothing(grid, tmp_path):
    submit(grid, {"task": "1"})
    document = grid.get("/v1/domains/grid/export").json()
    document["contributions"][0]["tags"] = {"bad:key": "v"}
    with TestClient(create_app(Settings(database_url=f"sqlite:///{tmp_path / 'bad.sqlite'}"))) as other:
        response = other.post("/v1/import", content=json.dumps(document))
        assert response.status_code == 422 and response.json()["error"]["type"] == "invalid_input"
        assert other.get("/v1/domains").json()["domains"] == []


def test_export_writes_out_any_stored_tag(grid, engine, database_url, tmp_path):
    """A value the checks refuse today (stored before them, or by hand) must not make every
    export of the domain a 500: the export writes it out, and an import checks it."""
    submit(grid, {"task": "v"})
    with engine.begin() as conn:
        conn.execute(text("UPDATE contributions SET tags = :t"), {"t": json.dumps({"task": "v\n"})})
    exported = grid.get("/v1/domains/grid/export")
    assert exported.status_code == 200, exported.text
    assert exported.json()["contributions"][0]["tags"] == {"task": "v\n"}
    path = tmp_path / "grid.json"
    written = CliRunner().invoke(cli, ["export", "grid", str(path), "--database-url", database_url])
    assert written.exit_code == 0, written.output
    assert json.loads(path.read_text())["contributions"][0]["tags"] == {"task": "v\n"}
    assert grid.delete("/v1/domains/grid").status_code == 204
    refused = grid.post("/v1/import", content=exported.content)
    assert refused.status_code == 422 and grid.get("/v1/domains/grid").status_code == 404
