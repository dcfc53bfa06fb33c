"""Export and import: counts and ledger move between stores, and nothing is imported twice."""

import json

import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from priorstore.app import create_app
from priorstore.ops.cli import app as cli
from priorstore.settings import Settings

from ..support import new_postgres_database

runner = CliRunner()


def _fill(http: TestClient) -> None:
    """A domain with Q-functions, trajectories and one retraction."""
    http.post("/v1/domains", json={"name": "maze", "actions": ["N", "S", "E", "W"], "pseudocount": 0.5})
    http.post(
        "/v1/domains/maze/q-functions", json={"observations": ["a", "b"], "q": [[1, 0, 0, 1], [0, 2, 0, 0]]}
    )
    gone = http.post("/v1/domains/maze/q-functions", json={"observations": ["c"], "q": [[0, 0, 0, 1]]}).json()
    http.post(
        "/v1/domains/maze/trajectories",
        json={
            "trajectories": [[{"obs": "a", "action": "E"}, {"obs": "d", "action": None}]],
            "mode": "visits",
        },
    )
    http.delete(f"/v1/domains/maze/contributions/{gone['id']}")


def _alpha(http: TestClient) -> dict[str, list[float]]:
    snapshot = http.get("/v1/domains/maze/snapshot").json()
    return dict(zip(snapshot["observations"], snapshot["alpha"], strict=True))


def _cli(*args: str) -> str:
    result = runner.invoke(cli, list(args))
    assert result.exit_code == 0, result.output
    return result.output


def test_round_trip_sqlite_postgres_sqlite_keeps_every_count(tmp_path):
    source_url = f"sqlite:///{tmp_path / 'source.sqlite'}"
    final_url = f"sqlite:///{tmp_path / 'final.sqlite'}"
    with TestClient(create_app(Settings(database_url=source_url))) as source:
        _fill(source)
        expected = _alpha(source)
        ledger = source.get("/v1/domains/maze/contributions").json()["contributions"]
    _cli("export", "maze", str(tmp_path / "one.json"), "--database-url", source_url)
    with new_postgres_database() as pg_url:
        assert "imported 3" in _cli("import", str(tmp_path / "one.json"), "--database-url", pg_url)
        _cli("export", "maze", str(tmp_path / "two.json"), "--database-url", pg_url)
    _cli("import", str(tmp_path / "two.json"), "--database-url", final_url)
    with TestClient(create_app(Settings(database_url=final_url))) as final:
        assert _alpha(final) == expected
        domain = final.get("/v1/domains/maze").json()
        assert domain["pseudocount"] == [0.5] * 4 and domain["n_contributions"] == 2
        moved = final.get("/v1/domains/maze/contributions").json()["contributions"]
        assert [c["label"] for c in moved] == [c["label"] for c in ledger]
        assert [c["retracted_at"] is None for c in moved] == [c["retracted_at"] is None for c in ledger]
    assert "maze: ok" in _cli("verify", "--database-url", final_url)


def test_importing_the_same_export_twice_counts_once(client):
    _fill(client)
    export = client.get("/v1/domains/maze/export").json()
    before, version = _alpha(client), client.get("/v1/domains/maze").json()["version"]
    again = client.post("/v1/import", content=json.dumps(export))
    assert again.status_code == 200
    assert again.json()["imported"] == 0 and again.json()["already_present"] == 3
    assert _alpha(client) == before
    assert client.get("/v1/domains/maze").json()["version"] == version


def test_import_merges_by_adding_counts(tmp_path, client):
    _fill(client)
    with TestClient(create_app(Settings(database_url=f"sqlite:///{tmp_path / 'other.sqlite'}"))) as other:
        other.post("/v1/domains", json={"name": "maze", "actions": ["N", "S", "E", "W"], "pseudocount": 1.0})
        other.post("/v1/domains/maze/q-functions", json={"observations": ["a"], "q": [[9, 0, 0, 0]]})
        result = other.post("/v1/import", content=json.dumps(client.get("/v1/domains/maze/export").json()))
        assert result.status_code == 200 and result.json()["imported"] == 3
        merged = _alpha(other)
    # "a": 1 (other's N) + 0.5 + 0.5 (split N/W) + 1 (E visit) over the other store's alpha0 of 1.
    assert merged["a"] == [2.5, 1, 2, 1.5]
    assert merged["b"] == [1, 2, 1, 1]


@pytest.mark.parametrize(
    "mutate",
    [
        lambda doc: doc.update(format="something-else"),
        lambda doc: doc["contributions"][0].update(delta="not base64!"),
        lambda doc: doc["domain"].update(actions=["N"]),
        lambda doc: doc.update(extra=1),
    ],
    ids=["format", "delta", "actions", "unknown-field"],
)
def test_a_bad_export_is_refused_and_changes_nothing(client, mutate):
    _fill(client)
    document = client.get("/v1/domains/maze/export").json()
    client.delete("/v1/domains/maze")
    mutate(document)
    refused = client.post("/v1/import", content=json.dumps(document))
    assert refused.status_code == 422
    assert set(refused.json()["error"]) == {"type", "message", "details"}
    assert client.get("/v1/domains").json()["domains"] == []


def test_import_into_a_domain_with_other_actions_is_a_conflict(client):
    _fill(client)
    document = client.get("/v1/domains/maze/export").json()
    client.delete("/v1/domains/maze")
    client.post("/v1/domains", json={"name": "maze", "actions": ["up", "down"], "pseudocount": 1.0})
    refused = client.post("/v1/import", content=json.dumps(document))
    assert refused.status_code == 409 and refused.json()["error"]["type"] == "conflict"
    assert client.get("/v1/domains/maze").json()["version"] == 0
