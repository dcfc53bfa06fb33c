"""A copy made by export and import keeps the original's history: its versions, and so its
past priors (`as_of`). Before, import numbered the live contributions one after another and
took a retracted one as never live, so a copy of a ledger with a retraction answered
`as_of` differently, and a replay against the copy broke."""

import json
from collections.abc import Callable, Iterator

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine, text

from priorstore.app import create_app
from priorstore.ops import transfer
from priorstore.ops.export_format import ExportedContribution
from priorstore.ops.verify import check_domain
from priorstore.settings import Settings

from ..support import past_snapshots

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


@pytest.fixture
def checkpointed(database_url: str) -> Iterator[TestClient]:
    """The app with a checkpoint every 2 versions, so past reads build several."""
    with TestClient(create_app(Settings(database_url=database_url, checkpoint_every=2))) as http:
        yield http


def _long_ledger(client: TestClient) -> None:
    """30 contributions with a retraction every few, tagged by task: 36 versions."""
    client.post("/v1/domains", json={"name": "maze", "actions": list("NSEW")})
    for i in range(30):
        body = {"observations": [f"o{i % 7}"], "q": [[0.0] * (i % 4) + [1.0] + [0.0] * (3 - i % 4)]}
        made = client.post(Q, json={**body, "tags": {"task": str(i % 3)}}).json()
        if i % 5 == 4:
            client.delete(f"/v1/domains/maze/contributions/{made['id']}")


READS_OF_THE_COPY = (
    ("/v1/domains/maze/snapshot", {}),
    ("/v1/domains/maze/snapshot", {"as_of": 3}),
    ("/v1/domains/maze/snapshot", {"exclude_tag": "task:1"}),
    ("/v1/domains/maze/priors", {"obs": "o1"}),
    ("/v1/domains/maze/priors", {"obs": "o1", "as_of": 20, "exclude_tag": "task:2"}),
    ("/v1/domains/maze/export", {}),
)


def _refused_while_importing(client: TestClient) -> None:
    for path, params in READS_OF_THE_COPY:
        response = client.get(path, params=params)
        assert response.status_code == 409, (path, params, response.text)
        assert response.json()["error"]["details"]["importing"] is True


class CutOff(Exception):
    """The import stops here, between two committed batches, as a kill -9 stops it."""


def test_a_copy_read_mid_import_and_cut_off_then_resumed_has_every_past_prior(
    checkpointed: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Reads during an import that keeps versions built checkpoints from a partial ledger
    and served them as immutable, wrong for good. Now they refuse until the ledger is whole,
    even after the import was cut off, and the resumed copy's past equals the original's."""
    client = checkpointed
    _long_ledger(client)
    export = client.get("/v1/domains/maze/export").json()
    version = client.get("/v1/domains/maze").json()["version"]
    original = past_snapshots(client, "maze", range(version + 1))
    assert client.delete("/v1/domains/maze").status_code == 204
    monkeypatch.setattr(transfer, "IMPORT_BATCH", 5)
    document = transfer.parse_document(json.dumps(export).encode())
    state = client.app.state  # type: ignore[attr-defined]
    passes = 0

    def contributions() -> Iterator[ExportedContribution]:
        nonlocal passes
        passes += 1
        for index, item in enumerate(document.contributions):
            if passes == 2 and index == 12:  # two batches of the copy are in
                _refused_while_importing(client)
                raise CutOff
            yield item

    with pytest.raises(CutOff):
        transfer.import_contributions(state.engine, document.domain, contributions, state.limits)
    _refused_while_importing(client)  # cut off: still refused, nothing derived was kept
    with state.engine.connect() as conn:
        assert conn.execute(text("SELECT COUNT(*) FROM checkpoints")).scalar_one() == 0
    resumed = client.post("/v1/import", content=json.dumps(export))
    assert resumed.status_code == 200, resumed.text
    assert (resumed.json()["imported"], resumed.json()["version"]) == (20, version)
    assert past_snapshots(client, "maze", range(version + 1)) == original
    assert check_domain(state.engine, "maze").ok


@pytest.mark.parametrize("jump", [20_000_000, 2**31 - 1])
def test_an_export_whose_versions_jump_is_refused(client: TestClient, jump: int) -> None:
    """One contribution at version 20,000,000 made the next read build 20,000 checkpoints;
    at 2**31 - 1 PostgreSQL's next write overflowed. A store's versions are dense."""
    _ledger_with_a_retraction(client)
    export = client.get("/v1/domains/maze/export").json()
    client.delete("/v1/domains/maze")
    export["contributions"][-1]["version"] = jump
    refused = client.post("/v1/import", content=json.dumps(export))
    assert refused.status_code == 422, refused.text
    assert refused.json()["error"]["details"] == {"field": "version", "versions": 5, "highest": jump}
    assert client.get("/v1/domains/maze").status_code == 404


def test_a_version_beyond_64_bits_is_refused(client: TestClient) -> None:
    _ledger_with_a_retraction(client)
    export = client.get("/v1/domains/maze/export").json()
    client.delete("/v1/domains/maze")
    export["contributions"][-1]["version"] = 2**63
    refused = client.post("/v1/import", content=json.dumps(export))
    assert refused.status_code == 422 and set(refused.json()["error"]) == {"type", "message", "details"}
    assert client.get("/v1/domains/maze").status_code == 404


def test_a_long_lived_store_goes_past_32_bit_versions(client: TestClient, engine: Engine) -> None:
    """Versions are BIGINT: past 2**31 - 1 a PostgreSQL write overflowed (a 500 each time)
    and a SQLite export was a 500."""
    _ledger_with_a_retraction(client)
    with engine.begin() as conn:  # a store that has lived long
        conn.execute(text("UPDATE domains SET version = :v"), {"v": 2**31 - 1})
    written = client.post(Q, json={"observations": ["d"], "q": [[0, 0, 0, 1]]})
    assert written.status_code == 201, written.text
    assert written.json()["version"] == 2**31
    exported = client.get("/v1/domains/maze/export")
    assert exported.status_code == 200 and exported.json()["contributions"][-1]["version"] == 2**31
    past = client.get("/v1/domains/maze/snapshot", params={"as_of": 2**31})
    assert past.status_code == 200 and "d" in past.json()["observations"]
