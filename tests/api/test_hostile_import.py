"""Imports are input like any other: a delta must be one the store could have computed itself.

Each corrupt document is refused whole with a 422 naming the contribution and the field, on
SQLite and PostgreSQL, and leaves the store as it was, with `verify` passing.
"""

import base64
import copy
import io
import json
import zipfile
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from priorstore.ops import transfer
from priorstore.ops.verify import check_all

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
