"""Export and import: counts and ledger move between stores, and nothing is imported twice.

Imports are input like any other: a delta must be one the store could have computed itself.
Each corrupt document is refused whole with a 422 naming the contribution and the field, on
SQLite and PostgreSQL, and leaves the store as it was, with `verify` passing.
"""

import base64
import copy
import io
import json
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from priorstore.app import create_app
from priorstore.ops import transfer
from priorstore.ops.cli import app as cli
from priorstore.ops.verify import check_all
from priorstore.settings import Settings

from ..support import cli_in_process, new_postgres_database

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


Document = dict[str, Any]


def _delta_blob(**arrays: np.ndarray) -> str:
    """A delta npz with whatever arrays a forger chose, base64-encoded as exports carry it."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, array in arrays.items():
            with archive.open(f"{name}.npy", "w") as entry:
                np.lib.format.write_array(entry, np.asarray(array), allow_pickle=False)
    return base64.b64encode(buffer.getvalue()).decode()


def _arrays(
    keys: list, key_index: list, action: list, count: list, dtypes: dict[str, Any] | None = None
) -> dict[str, np.ndarray]:
    dtypes = dtypes or {}
    return {
        "keys": np.asarray(keys, dtype=dtypes.get("keys", str)),
        "key_index": np.asarray(key_index, dtype=dtypes.get("key_index", np.int32)),
        "action": np.asarray(action, dtype=dtypes.get("action", np.int32)),
        "count": np.asarray(count, dtype=dtypes.get("count", np.float64)),
    }


def _contribution(uid: str, **arrays: np.ndarray) -> dict[str, Any]:
    return {
        "uid": uid,
        "kind": "q_function",
        "label": "",
        "weight": 1.0,
        "n_rows": 4,
        "created_at": "2026-12-01T00:00:00Z",
        "retracted_at": None,
        "delta": _delta_blob(**arrays),
    }


def _document(*contributions: dict[str, Any]) -> Document:
    return {
        "format": transfer.EXPORT_FORMAT,
        "domain": {"name": "forged", "actions": ["N", "S", "E", "W"]},
        "contributions": list(contributions),
    }


GOOD = _arrays(["a", "b"], [0, 1], [0, 2], [1.0, 1.0])


def _with(field: str, value: Any) -> Callable[[Document], None]:
    def change(document: Document) -> None:
        document["contributions"][-1][field] = value

    return change


def _delta(**arrays: np.ndarray) -> Callable[[Document], None]:
    return _with("delta", _delta_blob(**arrays))


CORRUPTIONS: dict[str, tuple[Callable[[Document], None], str]] = {
    "negative-count": (_delta(**_arrays(["a"], [0, 0], [0, 1], [4.0, -1.0])), "delta.count"),
    "fractional-action": (
        _delta(**_arrays(["a"], [0], [1.5], [1.0], {"action": np.float64})),
        "delta.action",
    ),
    "action-out-of-range": (_delta(**_arrays(["a"], [0], [4], [1.0])), "delta.action"),
    "byte-string-keys": (_delta(**_arrays([b"a"], [0], [0], [1.0], {"keys": "S1"})), "delta.keys"),
    "unsorted-keys": (_delta(**_arrays(["b", "a"], [0, 1], [0, 0], [1.0, 1.0])), "delta.keys"),
    "unused-key": (_delta(**_arrays(["a", "b"], [0], [0], [1.0])), "delta.keys"),
    "count-that-overflows": (_delta(**_arrays(["a"], [0], [0], [1e308])), "delta.count"),
    "nan-count": (_delta(**_arrays(["a"], [0], [0], [np.nan])), "delta.count"),
    "duplicate-cell": (_delta(**_arrays(["a"], [0, 0], [1, 1], [1.0, 1.0])), "delta.action"),
    "surrogate-key": (_delta(**_arrays(["a\ud800"], [0], [0], [1.0])), "delta.keys"),
    "nul-in-key": (_delta(**_arrays(["a\x00b"], [0], [0], [1.0])), "delta.keys"),
    "not-a-delta": (_with("delta", base64.b64encode(b"PK not a zip").decode()), "delta"),
}


def _state(http: TestClient) -> tuple[Any, ...]:
    domains = http.get("/v1/domains").json()["domains"]
    return tuple((d["name"], d["version"], d["n_contributions"], d["n_observations"]) for d in domains)


def _refused(http: TestClient, body: bytes | str, status: int = 422) -> dict[str, Any]:
    before = _state(http)
    response = http.post("/v1/import", content=body, headers={"Content-Type": "application/json"})
    assert response.status_code == status, response.text
    error = response.json()["error"]
    assert set(error) == {"type", "message", "details"}
    assert _state(http) == before
    assert all(check.ok for check in check_all(http.app.state.engine))  # type: ignore[attr-defined]
    return error


@pytest.mark.parametrize("corruption", list(CORRUPTIONS))
def test_a_corrupt_delta_is_refused_whole_naming_the_contribution_and_field(
    client: TestClient, corruption: str
) -> None:
    change, field = CORRUPTIONS[corruption]
    document = _document(_contribution("good1", **GOOD), _contribution("bad1", **GOOD))
    change(document)
    error = _refused(client, json.dumps(document))
    assert error["details"] == {"contribution": 1, "uid": "bad1", "field": field}
    assert client.get("/v1/domains/forged").status_code == 404  # not even the domain was created


def test_a_uid_twice_is_refused(client: TestClient) -> None:
    document = _document(_contribution("same", **GOOD), _contribution("same", **GOOD))
    assert _refused(client, json.dumps(document))["details"]["field"] == "uid"


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("weight", "NaN"),
        ("weight", -1.0),
        ("n_rows", 1.5),
        ("kind", "bogus"),
        ("uid", "u" * 40),
        ("label", "x" * 300),
        ("label", "nul\x00inside"),
    ],
    ids=[
        "nan-weight",
        "negative-weight",
        "fractional-rows",
        "unknown-kind",
        "long-uid",
        "long-label",
        "nul-label",
    ],
)
def test_a_malformed_contribution_field_is_refused(client: TestClient, field: str, value: Any) -> None:
    document = _document(_contribution("good1", **GOOD))
    document["contributions"][0][field] = "@@@" if value == "NaN" else value
    body = json.dumps(document).replace('"@@@"', "NaN")
    _refused(client, body)


def test_a_nul_in_the_domain_description_is_refused(client: TestClient) -> None:
    document = _document(_contribution("good1", **GOOD))
    document["domain"]["description"] = "a\x00b"
    _refused(client, json.dumps(document))


def _export(http: TestClient) -> Document:
    http.post("/v1/domains", json={"name": "maze", "actions": ["N", "S", "E", "W"], "pseudocount": 1.0})
    for i in range(7):
        http.post(
            "/v1/domains/maze/q-functions", json={"observations": [f"o{i}", "x"], "q": [[1, 0, 0, 0]] * 2}
        )
    retracted = http.post("/v1/domains/maze/q-functions", json={"observations": ["r"], "q": [[0, 1, 0, 0]]})
    http.delete(f"/v1/domains/maze/contributions/{retracted.json()['id']}")
    exported = http.get("/v1/domains/maze/export").json()
    assert http.delete("/v1/domains/maze").status_code == 204
    return exported


def test_an_import_in_batches_resumes_where_a_partial_one_stopped(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Batches of three: the first half imported alone, then the whole, counts each once."""
    monkeypatch.setattr(transfer, "IMPORT_BATCH", 3)
    document = _export(client)
    half = copy.deepcopy(document)
    half["contributions"] = half["contributions"][:4]
    assert client.post("/v1/import", json=half).json()["imported"] == 4
    result = client.post("/v1/import", json=document).json()
    # The original's version: 8 applied and 1 retracted (a copy keeps the export's history).
    assert (result["imported"], result["already_present"], result["version"]) == (4, 4, 9)
    domain = client.get("/v1/domains/maze").json()
    assert (domain["version"], domain["n_contributions"]) == (9, 7)
    alpha = dict(
        zip(
            *(client.get("/v1/domains/maze/snapshot").json()[k] for k in ("observations", "alpha")),
            strict=True,
        )
    )
    assert alpha["x"] == [8.0, 1.0, 1.0, 1.0] and "r" not in alpha
    assert all(check.ok for check in check_all(client.app.state.engine))  # type: ignore[attr-defined]
    again = client.post("/v1/import", json=document).json()
    assert (again["imported"], again["already_present"]) == (0, 8)


def test_the_cli_streams_an_import_and_refuses_a_corrupt_one_whole(
    sqlite_store: tuple[Path, str], tmp_path: Path
) -> None:
    _, url = sqlite_store
    good = _contribution("good1", **GOOD)
    bad = _contribution("bad1", **_arrays(["a"], [0, 0], [0, 1], [4.0, -1.0]))
    corrupt = tmp_path / "corrupt.json"
    corrupt.write_text(json.dumps(_document(good, bad)))
    result = runner.invoke(cli, ["import", str(corrupt), "--database-url", url])
    assert (
        result.exit_code == 1 and "contribution 1 (bad1)" in result.stderr and "delta.count" in result.stderr
    )
    sound = tmp_path / "sound.json"
    sound.write_text(json.dumps(_document(good, _contribution("good2", **GOOD))))
    assert "imported 2" in runner.invoke(cli, ["import", str(sound), "--database-url", url]).output
    assert "imported 0" in runner.invoke(cli, ["import", str(sound), "--database-url", url]).output
    assert cli_in_process("verify", "--database-url", url)[0] == 0
