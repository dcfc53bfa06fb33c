"""The same answer on every route, taken from the published OpenAPI paths so a new route joins
by itself: a JSON body sent as another media type is a clear 415, and every timestamp in
every body and error ends in "Z". The docs page loads with no network."""

import io
import re
from collections.abc import Iterator
from typing import Any

import numpy as np
import orjson
import pytest
from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.settings import Settings
from priorstore.store import api_keys

DOMAIN = "maze"
ACTIONS = ["N", "S", "E", "W"]
Q_BODY = {"observations": ["a", "b"], "q": [[1, 0, 0, 0], [0, 0, 2, 0]]}
STAMP = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d")
SPEC = create_app(Settings(database_url="sqlite://", access_log=False)).openapi()
OPERATIONS = [(method.upper(), path) for path, ops in SPEC["paths"].items() for method in ops]
WITH_BODY = [
    (method.upper(), path)
    for path, ops in SPEC["paths"].items()
    for method, op in ops.items()
    if "requestBody" in op
]


@pytest.fixture
def http(database_url: str) -> Iterator[TestClient]:
    """An admin's client, so key routes answer too and a key made mid-test locks nothing out."""
    with TestClient(create_app(Settings(database_url=database_url, access_log=False))) as client:
        admin, _ = api_keys.create(client.app.state.engine, "admin")  # type: ignore[attr-defined]
        client.headers["Authorization"] = f"Bearer {admin}"
        assert client.post("/v1/domains", json={"name": DOMAIN, "actions": ACTIONS}).status_code == 201
        yield client


def valid_body(http: TestClient, path: str) -> Any:
    """A body the route would accept as JSON."""
    if path == "/v1/domains":
        return {"name": "other", "actions": ACTIONS}
    if path.endswith("/q-functions"):
        return Q_BODY
    if path.endswith("/trajectories"):
        return {"trajectories": [[{"obs": "a", "action": "N"}]]}
    if path.endswith("/priors/query"):
        return {"observations": ["a"]}
    if path == "/v1/import":
        document = http.get(f"/v1/domains/{DOMAIN}/export").json()
        document["domain"]["name"] = "imported"
        return document
    if path == "/v1/keys":
        return {"role": "admin"}
    raise AssertionError(f"no example body for {path}: add one")


def state(http: TestClient) -> tuple[Any, ...]:
    domains = http.get("/v1/domains").json()["domains"]
    return tuple((d["name"], d["version"], d["n_contributions"]) for d in domains), len(
        http.get("/v1/keys").json()["keys"]
    )


@pytest.mark.parametrize("media", ["text/plain", "application/x-www-form-urlencoded", "text/csv"])
@pytest.mark.parametrize(("method", "path"), WITH_BODY)
def test_a_json_body_sent_as_another_media_type_is_a_415_that_changes_nothing(
    http: TestClient, method: str, path: str, media: str
) -> None:
    path = path.replace("{name}", DOMAIN)
    body = orjson.dumps(valid_body(http, path))
    before = state(http)
    response = http.request(method, path, content=body, headers={"Content-Type": media})
    assert response.status_code == 415, response.text
    error = response.json()["error"]
    assert error["type"] == "unsupported_media_type"
    assert media.split("/")[1] in error["message"]
    assert "application/json" in error["details"]["accepted"]
    assert state(http) == before
    # and the same body as JSON is taken, so the 415 was about the media type alone
    accepted = http.request(method, path, content=body, headers={"Content-Type": "application/json"})
    assert accepted.status_code in (200, 201), accepted.text


def timestamps(value: Any) -> Iterator[str]:
    if isinstance(value, dict):
        for item in value.values():
            yield from timestamps(item)
    elif isinstance(value, list):
        for item in value:
            yield from timestamps(item)
    elif isinstance(value, str) and STAMP.match(value):
        yield value


def requests_for(http: TestClient, method: str, path: str) -> list[tuple[str, str, Any]]:
    """Requests that reach each operation, answers and errors both."""
    contribution = http.post(f"/v1/domains/{DOMAIN}/q-functions", json=Q_BODY).json()["id"]
    concrete = path.replace("{name}", DOMAIN).replace("{contribution_id}", str(contribution))
    if "{prefix}" in concrete:
        prefix = http.post("/v1/keys", json={"role": "admin", "label": "to revoke"}).json()["prefix"]
        concrete = concrete.replace("{prefix}", prefix)
    if method in ("POST",):
        return [(method, concrete, valid_body(http, concrete)), (method, concrete, {"bad": 1})]
    if method == "DELETE" and "contributions" in concrete:
        return [(method, concrete, None), (method, concrete, None)]  # the second is a 409 with a time
    if concrete.endswith("/priors"):
        concrete += "?obs=a"
    return [(method, concrete, None), (method, concrete.replace(DOMAIN, "missing"), None)]


@pytest.mark.parametrize(("method", "path"), OPERATIONS)
def test_every_timestamp_on_every_route_ends_in_z(http: TestClient, method: str, path: str) -> None:
    seen = 0
    for verb, url, body in requests_for(http, method, path):
        response = http.request(verb, url, json=body)
        assert response.status_code < 500, response.text
        if response.headers.get("content-type", "").startswith("application/json"):
            for stamp in timestamps(response.json()):
                assert stamp.endswith("Z"), (url, stamp)
                seen += 1
    if path.startswith("/v1/domains/{name}/contributions") or path == "/v1/keys":
        assert seen, "this route answers with timestamps; none were checked"


def ends_in_one_newline(body: bytes) -> bool:
    return body.endswith((b"}\n", b"]\n")) and not body[:-1].endswith(b"\n")


def test_every_json_answer_ends_in_one_newline(http: TestClient, database_url: str) -> None:
    """So that answers printed one after another (the README's curl block) come one a line."""
    seen = 0
    deleting_the_domain_last = sorted(OPERATIONS, key=lambda op: op == ("DELETE", "/v1/domains/{name}"))
    for method, path in deleting_the_domain_last:
        for verb, url, body in requests_for(http, method, path):
            response = http.request(verb, url, json=body)
            if response.headers.get("content-type", "").startswith("application/json"):
                assert ends_in_one_newline(response.content), (verb, url, response.content[-40:])
                seen += 1
    assert seen >= 2 * len(OPERATIONS) - 4  # answers and errors alike (a 204 and a 304 have no body)
    # the refusals of the layer in front of the routes
    wrong_key = http.get("/v1/domains", headers={"Authorization": "Bearer nope"})
    assert wrong_key.status_code == 401 and ends_in_one_newline(wrong_key.content)
    small = Settings(database_url=database_url, access_log=False, max_body_bytes=64)
    with TestClient(create_app(small)) as tight:
        too_large = tight.post(
            "/v1/domains", json={"name": "x" * 64, "actions": ACTIONS}, headers=http.headers
        )
    assert too_large.status_code == 413 and ends_in_one_newline(too_large.content)
    # a binary snapshot stays as it is
    assert http.post("/v1/domains", json={"name": DOMAIN, "actions": ACTIONS}).status_code == 201
    npz = http.get(f"/v1/domains/{DOMAIN}/snapshot", params={"format": "npz"})
    assert npz.content.startswith(b"PK") and set(np.load(io.BytesIO(npz.content))) >= {"alpha", "actions"}


def test_a_second_retraction_names_its_time_in_z(http: TestClient) -> None:
    contribution = http.post(f"/v1/domains/{DOMAIN}/q-functions", json=Q_BODY).json()["id"]
    assert http.delete(f"/v1/domains/{DOMAIN}/contributions/{contribution}").status_code == 200
    again = http.delete(f"/v1/domains/{DOMAIN}/contributions/{contribution}")
    assert again.status_code == 409
    assert again.json()["error"]["details"]["retracted_at"].endswith("Z")


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_the_docs_load_from_local_assets(tmp_path, page: str) -> None:
    """Every script and stylesheet the page names is served by the app itself: no CDN."""
    settings = Settings(database_url=f"sqlite:///{tmp_path / 's.sqlite'}", access_log=False)
    with TestClient(create_app(settings)) as http:
        html = http.get(page)
        assert html.status_code == 200
        assets = re.findall(r'(?:src|href)="([^"]+)"', html.text)
        assets += re.findall(r"url: '([^']+)'", html.text) + re.findall(r'spec-url="([^"]+)"', html.text)
        assert any(a.endswith(".js") for a in assets), html.text
        for asset in assets:
            assert asset.startswith("/"), f"{page} loads {asset} from outside the store"
            assert http.get(asset).status_code == 200, asset
