"""A copy made by export and import keeps the original's history: its versions, and so its
past priors (`as_of`). Before, import numbered the live contributions one after another and
took a retracted one as never live, so a copy of a ledger with a retraction answered
`as_of` differently, and a replay against the copy broke."""

import json
from collections.abc import Callable

import pytest
from fastapi.testclient import TestClient

Q = "/v1/domains/maze/q-functions"


def _ledger_with_a_retraction(client: TestClient) -> None:
    """Versions: 1, 2, 3 applied; 4 retracts the first; 5 applied."""
    client.post("/v1/domains", json={"name": "maze", "actions": list("NSEW")})
    first = client.post(Q, json={"observations": ["a"], "q": [[1, 0, 0, 0]]}).json()
    client.post(Q, json={"observations": ["a", "b"], "q": [[0, 1, 0, 0], [0, 0, 1, 0]]})
    client.post(Q, json={"observations": ["c"], "q": [[0, 0, 0, 1]]})
    client.delete(f"/v1/domains/maze/contributions/{first['id']}")
    client.post(Q, json={"observations": ["b"], "q": [[1, 0, 0, 0]]})


def _history(client: TestClient) -> list[dict]:
    return [client.get("/v1/domains/maze/snapshot", params={"as_of": n}).json()["alpha"] for n in range(6)]


def _versions(client: TestClient) -> list[tuple[int, int | None]]:
    ledger = client.get("/v1/domains/maze/contributions").json()["contributions"]
    return [(c["version"], c["retracted_version"]) for c in ledger]


def test_a_copy_keeps_every_version_and_every_past_prior(client: TestClient) -> None:
    _ledger_with_a_retraction(client)
    export = client.get("/v1/domains/maze/export").json()
    history, versions = _history(client), _versions(client)
    assert client.delete("/v1/domains/maze").status_code == 204
    copied = client.post("/v1/import", content=json.dumps(export))
    assert copied.status_code == 200 and copied.json()["version"] == 5
    assert client.get("/v1/domains/maze").json()["version"] == 5
    assert _versions(client) == versions
    assert _history(client) == history
    again = client.post("/v1/import", content=json.dumps(export)).json()
    assert (again["imported"], again["version"]) == (0, 5)


def test_an_import_into_a_domain_with_its_own_ledger_numbers_after_it(client: TestClient) -> None:
    _ledger_with_a_retraction(client)
    export = client.get("/v1/domains/maze/export").json()
    client.delete("/v1/domains/maze")
    client.post("/v1/domains", json={"name": "maze", "actions": list("NSEW")})
    client.post(Q, json={"observations": ["z"], "q": [[1, 0, 0, 0]]})  # version 1, not the export's
    merged = client.post("/v1/import", content=json.dumps(export)).json()
    assert merged["version"] == 1 + 3  # the export's three live contributions, numbered after it


@pytest.mark.parametrize(
    ("index", "field", "value_of"),
    [
        (2, "version", lambda c: c[1]["version"]),  # an apply at an earlier apply's version
        (1, "version", lambda c: c[0]["retracted_version"]),  # an apply at a retraction's
        (0, "retracted_version", lambda c: c[0]["version"]),  # a retraction before its apply
    ],
)
def test_an_export_whose_versions_clash_is_refused_and_changes_nothing(
    client: TestClient, index: int, field: str, value_of: Callable[[list[dict]], int]
) -> None:
    _ledger_with_a_retraction(client)
    export = client.get("/v1/domains/maze/export").json()
    client.delete("/v1/domains/maze")
    contributions = export["contributions"]
    contributions[index][field] = value_of(contributions)
    refused = client.post("/v1/import", content=json.dumps(export))
    assert refused.status_code == 422
    assert refused.json()["error"]["details"] == {
        "contribution": index,
        "uid": contributions[index]["uid"],
        "field": field,
    }
    assert client.get("/v1/domains/maze").status_code == 404
