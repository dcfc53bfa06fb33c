"""Who may do what: every endpoint against every kind of caller, and the CLI that makes keys.

The matrix runs on one app (SQLite) with the key cache off, so a revoked key fails at once.
Each cell prepares what its request needs (a fresh domain to delete, a contribution to
retract, a key to revoke) with an unscoped admin key, then sends the request as the caller.
"""

import hashlib
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from itertools import count
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, select

from priorstore.app import create_app
from priorstore.settings import Settings
from priorstore.store import api_keys
from priorstore.store.models import api_keys_table

from ..support import PRIORSTORE, free_port, running_server

DOMAIN = "maze"
ACTIONS = ["N", "S", "E", "W"]
Q_BODY = {"observations": ["a", "b"], "q": [[1, 0, 0, 0], [0, 0, 2, 0]]}
ROLE_RANK = {"reader": 0, "writer": 1, "admin": 2}
OPEN_PATHS = {"/healthz", "/readyz"}
#: The matrix's domain has structured keys (one feature, the key itself), so its features read.
STRUCTURED = {
    "actions": ACTIONS,
    "encoder": "maze.v1",
    "features": {"separator": "", "features": [{"name": "cell", "values": ["a", "b"]}]},
}
_names = count()


def fresh_name() -> str:
    return f"d{next(_names)}"


@dataclass(frozen=True)
class Caller:
    """Who sends the request: a header (or none), and the role and scope it should carry."""

    name: str
    authorization: str | None
    role: str | None = None  # None: the key is missing, unknown or revoked
    domain: str | None = None


@dataclass
class Request:
    method: str
    path: str
    json: Any = None
    target: str | None = None  # the domain the request names, in its path or body


@dataclass(frozen=True)
class Endpoint:
    method: str
    route: str
    role: str
    success: int
    prepare: Callable[[httpx.Client], Request] = field(repr=False)
    unscoped_only: bool = False  # key management: a domain-scoped key never may


def _contribution(admin: httpx.Client) -> int:
    response = admin.post(f"/v1/domains/{DOMAIN}/q-functions", json=Q_BODY)
    assert response.status_code == 201, response.text
    return response.json()["id"]


def _domain(admin: httpx.Client) -> str:
    name = fresh_name()
    assert (
        admin.post("/v1/domains", json={"name": name, "actions": ACTIONS, "pseudocount": 1.0}).status_code
        == 201
    )
    return name


def _reader_key_prefix(admin: httpx.Client) -> str:
    response = admin.post("/v1/keys", json={"role": "reader"})
    assert response.status_code == 201
    return response.json()["prefix"]


def _export(admin: httpx.Client) -> dict:
    return admin.get(f"/v1/domains/{DOMAIN}/export").json()


def _new(name: str) -> Request:
    return Request("POST", "/v1/domains", {"name": name, "actions": ACTIONS}, target=name)


D = f"/v1/domains/{DOMAIN}"
ENDPOINTS = [
    Endpoint("POST", "/v1/domains", "admin", 201, lambda a: _new(fresh_name())),
    Endpoint("GET", "/v1/domains", "reader", 200, lambda a: Request("GET", "/v1/domains")),
    Endpoint("GET", "/v1/info", "reader", 200, lambda a: Request("GET", "/v1/info")),
    # Every domain's name and version: not for a key limited to one.
    Endpoint("GET", "/metrics", "reader", 200, lambda a: Request("GET", "/metrics"), unscoped_only=True),
    Endpoint("GET", "/v1/domains/{name}", "reader", 200, lambda a: Request("GET", D, target=DOMAIN)),
    Endpoint(
        "DELETE",
        "/v1/domains/{name}",
        "admin",
        204,
        lambda a: (lambda n: Request("DELETE", f"/v1/domains/{n}", target=n))(_domain(a)),
    ),
    Endpoint(
        "POST",
        "/v1/domains/{name}/q-functions",
        "writer",
        201,
        lambda a: Request("POST", f"{D}/q-functions", Q_BODY, DOMAIN),
    ),
    Endpoint(
        "POST",
        "/v1/domains/{name}/trajectories",
        "writer",
        201,
        lambda a: Request(
            "POST", f"{D}/trajectories", {"trajectories": [[{"obs": "a", "action": "N"}]]}, DOMAIN
        ),
    ),
    Endpoint(
        "GET",
        "/v1/domains/{name}/contributions",
        "reader",
        200,
        lambda a: Request("GET", f"{D}/contributions", target=DOMAIN),
    ),
    Endpoint(
        "DELETE",
        "/v1/domains/{name}/contributions/{contribution_id}",
        "writer",
        200,
        lambda a: Request("DELETE", f"{D}/contributions/{_contribution(a)}", target=DOMAIN),
    ),
    Endpoint(
        "GET",
        "/v1/domains/{name}/priors",
        "reader",
        200,
        lambda a: Request("GET", f"{D}/priors?obs=a", None, DOMAIN),
    ),
    Endpoint(
        "POST",
        "/v1/domains/{name}/priors/query",
        "reader",
        200,
        lambda a: Request("POST", f"{D}/priors/query", {"observations": ["a"]}, DOMAIN),
    ),
    Endpoint(
        "GET",
        "/v1/domains/{name}/features",
        "reader",
        200,
        lambda a: Request("GET", f"{D}/features", None, DOMAIN),
    ),
    Endpoint(
        "GET",
        "/v1/domains/{name}/snapshot",
        "reader",
        200,
        lambda a: Request("GET", f"{D}/snapshot", None, DOMAIN),
    ),
    Endpoint(
        "GET",
        "/v1/domains/{name}/export",
        "reader",
        200,
        lambda a: Request("GET", f"{D}/export", None, DOMAIN),
    ),
    Endpoint("POST", "/v1/import", "admin", 200, lambda a: Request("POST", "/v1/import", _export(a), DOMAIN)),
    Endpoint("GET", "/v1/keys", "admin", 200, lambda a: Request("GET", "/v1/keys"), unscoped_only=True),
    Endpoint(
        "POST",
        "/v1/keys",
        "admin",
        201,
        lambda a: Request("POST", "/v1/keys", {"role": "reader"}),
        unscoped_only=True,
    ),
    Endpoint(
        "DELETE",
        "/v1/keys/{prefix}",
        "admin",
        200,
        lambda a: Request("DELETE", f"/v1/keys/{_reader_key_prefix(a)}"),
        unscoped_only=True,
    ),
]
CALLERS = [
    "no key",
    "bad key",
    "malformed header",
    "revoked key",
    "reader",
    "writer",
    "admin",
    "admin of another domain",
    "writer of this domain",
    "admin of this domain",
]


def expected_status(caller: Caller, endpoint: Endpoint, target: str | None) -> int:
    if caller.role is None:
        return 401
    if ROLE_RANK[caller.role] < ROLE_RANK[endpoint.role]:
        return 403
    if caller.domain is not None and (
        endpoint.unscoped_only or (target is not None and target != caller.domain)
    ):
        return 403
    return endpoint.success


def assert_error(response: httpx.Response, status: int, error_type: str) -> None:
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"}
    assert set(body["error"]) == {"type", "message", "details"}
    assert body["error"]["type"] == error_type
    assert isinstance(body["error"]["message"], str) and body["error"]["message"]


class Store:
    def __init__(self, client: TestClient) -> None:
        self.http = client
        engine = client.app.state.engine  # type: ignore[attr-defined]
        admin_key, _ = api_keys.create(engine, "admin", None, "matrix admin")
        self.admin = TestClient(client.app, headers={"Authorization": f"Bearer {admin_key}"})
        revoked, info = api_keys.create(engine, "admin", None, "revoked")
        api_keys.revoke(engine, info.prefix)
        self.callers: dict[str, Caller] = {
            "no key": Caller("no key", None),
            "bad key": Caller("bad key", "Bearer ps_00000000_" + "x" * 43),
            "malformed header": Caller("malformed header", "Basic dXNlcjpwYXNz"),
            "revoked key": Caller("revoked key", f"Bearer {revoked}"),
        }
        for role, domain, name in [
            ("reader", None, "reader"),
            ("writer", None, "writer"),
            ("admin", None, "admin"),
            ("admin", "elsewhere", "admin of another domain"),
            ("writer", DOMAIN, "writer of this domain"),
            ("admin", DOMAIN, "admin of this domain"),
        ]:
            key, _ = api_keys.create(engine, role, domain, name)
            self.callers[name] = Caller(name, f"Bearer {key}", role, domain)
        assert (
            self.admin.post(
                "/v1/domains", json={**STRUCTURED, "name": DOMAIN, "pseudocount": 1.0}
            ).status_code
            == 201
        )
        assert (
            self.admin.post(
                "/v1/domains", json={"name": "elsewhere", "actions": ACTIONS, "pseudocount": 1.0}
            ).status_code
            == 201
        )
        _contribution(self.admin)


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Store]:
    url = f"sqlite:///{tmp_path_factory.mktemp('auth') / 'store.sqlite'}"
    app = create_app(Settings(database_url=url, auth_cache_seconds=0, access_log=False))
    with TestClient(app) as client:
        yield Store(client)


@pytest.mark.parametrize("caller_name", CALLERS)
@pytest.mark.parametrize("endpoint", ENDPOINTS, ids=lambda e: f"{e.method} {e.route}")
def test_every_endpoint_for_every_caller(store: Store, endpoint: Endpoint, caller_name: str) -> None:
    caller = store.callers[caller_name]
    request = endpoint.prepare(store.admin)
    headers = {"Authorization": caller.authorization} if caller.authorization else {}
    before = store.admin.get(f"/v1/domains/{DOMAIN}").json()["version"]
    response = store.http.request(request.method, request.path, json=request.json, headers=headers)
    status = expected_status(caller, endpoint, request.target)
    if status == 401:
        assert_error(response, 401, "unauthorized")
    elif status == 403:
        assert_error(response, 403, "forbidden")
    else:
        assert response.status_code == status, response.text
    if status in (401, 403):  # a refused request changes nothing
        assert store.admin.get(f"/v1/domains/{DOMAIN}").json()["version"] == before


def test_the_matrix_covers_every_route(store: Store) -> None:
    """A new route in the published schema must join the matrix, or be deliberately open."""
    published = store.http.app.openapi()["paths"]  # type: ignore[attr-defined]
    routes = {
        (method.upper(), path) for path, ops in published.items() if path not in OPEN_PATHS for method in ops
    }
    assert routes == {(e.method, e.route) for e in ENDPOINTS}


@pytest.mark.parametrize("caller_name", CALLERS)
def test_health_and_readiness_stay_open(store: Store, caller_name: str) -> None:
    caller = store.callers[caller_name]
    headers = {"Authorization": caller.authorization} if caller.authorization else {}
    for path in ("/healthz", "/readyz"):
        assert store.http.get(path, headers=headers).status_code == 200


def test_info_shows_where_the_database_is_only_to_keys_for_every_domain(store: Store) -> None:
    for name in ("reader", "admin"):
        info = store.http.get("/v1/info", headers={"Authorization": store.callers[name].authorization or ""})
        assert info.json()["database"].endswith("store.sqlite")
    for name in ("writer of this domain", "admin of another domain"):
        info = store.http.get("/v1/info", headers={"Authorization": store.callers[name].authorization or ""})
        assert info.status_code == 200 and info.json()["database"] is None
        assert info.json()["read_replicas"] == []


def test_a_scraper_reads_metrics_with_the_metrics_token_and_nothing_else(tmp_path) -> None:
    token = "scrape-" + "t" * 24
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'm.sqlite'}", metrics_token=token)
    with TestClient(create_app(settings)) as http:
        api_keys.create(http.app.state.engine, "admin", None, "admin")  # type: ignore[attr-defined]
        page = http.get("/metrics", headers={"Authorization": f"Bearer {token}"})
        assert page.status_code == 200 and "priorstore_http_requests" in page.text
        assert_error(http.get("/metrics"), 401, "unauthorized")
        assert_error(
            http.get("/metrics", headers={"Authorization": "Bearer scrape-wrong"}), 401, "unauthorized"
        )
        domains = http.get("/v1/domains", headers={"Authorization": f"Bearer {token}"})
        assert_error(domains, 401, "unauthorized")  # the token opens /metrics only


def test_a_scoped_key_lists_only_its_domain(store: Store) -> None:
    headers = {"Authorization": store.callers["writer of this domain"].authorization or ""}
    names = [d["name"] for d in store.http.get("/v1/domains", headers=headers).json()["domains"]]
    assert names == [DOMAIN]


# Auth switches on by itself: off with no key, on from the first key created (and it stays on
# when keys are revoked), and on from the start
# with require_auth. These run on SQLite and PostgreSQL through conftest's fixtures.


@pytest.fixture
def settings(database_url: str) -> Settings:
    return Settings(database_url=database_url, auth_cache_seconds=0, access_log=False)


def test_auth_is_off_until_a_key_exists_then_on(client: TestClient, engine) -> None:  # type: ignore[no-untyped-def]
    assert (
        client.post("/v1/domains", json={"name": DOMAIN, "actions": ACTIONS, "pseudocount": 1.0}).status_code
        == 201
    )
    assert client.get("/v1/domains").status_code == 200
    key, _ = api_keys.create(engine, "reader")
    assert_error(client.get("/v1/domains"), 401, "unauthorized")
    assert client.get("/v1/domains", headers={"Authorization": f"Bearer {key}"}).status_code == 200
    assert_error(client.post(f"/v1/domains/{DOMAIN}/q-functions", json=Q_BODY), 401, "unauthorized")
    assert client.get(f"/v1/domains/{DOMAIN}").json()["error"]["type"] == "unauthorized"


def test_revoking_the_last_key_keeps_the_store_closed(client: TestClient, engine) -> None:  # type: ignore[no-untyped-def]
    key, info = api_keys.create(engine, "admin")
    api_keys.revoke(engine, info.prefix)
    assert_error(client.get("/v1/domains"), 401, "unauthorized")
    assert_error(client.get("/v1/domains", headers={"Authorization": f"Bearer {key}"}), 401, "unauthorized")


def test_require_auth_refuses_everyone_before_any_key_exists(database_url: str) -> None:
    app = create_app(Settings(database_url=database_url, require_auth=True, access_log=False))
    with TestClient(app) as client:
        assert_error(client.get("/v1/domains"), 401, "unauthorized")
        assert_error(
            client.post("/v1/domains", json={"name": DOMAIN, "actions": ACTIONS, "pseudocount": 1.0}),
            401,
            "unauthorized",
        )
        assert client.get("/healthz").status_code == 200
        assert client.get("/readyz").status_code == 200


def test_a_revoked_key_stops_working_within_the_cache_time(tmp_path) -> None:  # type: ignore[no-untyped-def]
    app = create_app(Settings(database_url=f"sqlite:///{tmp_path / 's.sqlite'}", auth_cache_seconds=0.2))
    with TestClient(app) as client:
        api_keys.create(client.app.state.engine, "admin")  # type: ignore[attr-defined]  # keeps auth on
        key, info = api_keys.create(client.app.state.engine, "reader")  # type: ignore[attr-defined]
        headers = {"Authorization": f"Bearer {key}"}
        assert client.get("/v1/domains", headers=headers).status_code == 200
        api_keys.revoke(client.app.state.engine, info.prefix)  # type: ignore[attr-defined]
        revoked_at = time.monotonic()
        while True:
            asked_at = time.monotonic()  # a stalled machine may hold an answer that began in time
            if client.get("/v1/domains", headers=headers).status_code != 200:
                break
            assert asked_at - revoked_at < 2.0, "the revoked key still worked 2 s after its revocation"
            time.sleep(0.05)
        assert_error(client.get("/v1/domains", headers=headers), 401, "unauthorized")


# The CLI, as an operator uses it.


def cli(*args: str, url: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(PRIORSTORE), *args, "--database-url", url], capture_output=True, text=True, timeout=60
    )


def test_cli_keys_create_list_revoke(tmp_path) -> None:  # type: ignore[no-untyped-def]
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    # --force: a writer as the first key is refused otherwise (tests/system/test_cli_safety.py)
    created = cli(
        "keys", "create", "--role", "writer", "--domain", DOMAIN, "--label", "ci", "--force", url=url
    )
    assert created.returncode == 0, created.stderr
    lines = created.stdout.splitlines()
    assert len(lines) == 1 and lines[0].startswith("ps_")  # the key, alone on stdout, once
    key = lines[0]
    prefix = key.split("_")[1]
    assert prefix in created.stderr and key not in created.stderr

    listed = cli("keys", "list", url=url)
    assert listed.returncode == 0
    assert prefix in listed.stdout and "writer" in listed.stdout and DOMAIN in listed.stdout
    assert key not in listed.stdout and key.split("_", 2)[2] not in listed.stdout

    engine = create_engine(url)
    api_keys.create(engine, "admin")  # another live key, so auth stays on after the revocation below
    with engine.connect() as conn:
        row = conn.execute(select(api_keys_table).where(api_keys_table.c.prefix == prefix)).one()
    engine.dispose()
    assert row.key_hash == hashlib.sha256(key.encode()).hexdigest()  # only the hash is kept
    assert key not in " ".join(str(value) for value in row)

    app = create_app(Settings(database_url=url, auth_cache_seconds=0, access_log=False))
    with TestClient(app) as client:
        headers = {"Authorization": f"Bearer {key}"}
        assert client.get(f"/v1/domains/{DOMAIN}", headers=headers).status_code == 404  # allowed, absent
        assert_error(client.get("/v1/domains/other", headers=headers), 403, "forbidden")
        revoked = cli("keys", "revoke", prefix, url=url)
        assert revoked.returncode == 0 and prefix in revoked.stdout
        assert_error(client.get(f"/v1/domains/{DOMAIN}", headers=headers), 401, "unauthorized")


def test_serve_refuses_a_public_address_without_keys(tmp_path) -> None:  # type: ignore[no-untyped-def]
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    port = str(free_port())
    refused = subprocess.run(
        [str(PRIORSTORE), "serve", "--host", "0.0.0.0", "--port", port, "--database-url", url],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert refused.returncode == 2
    assert "--insecure" in refused.stderr


@pytest.mark.parametrize("guard", ["--insecure", "a key exists"])
def test_serve_binds_a_public_address_when_guarded_or_told_to(tmp_path, guard: str) -> None:  # type: ignore[no-untyped-def]
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    args = ["--host", "0.0.0.0"]
    if guard == "a key exists":
        assert cli("keys", "create", "--role", "admin", url=url).returncode == 0
    else:
        args.append(guard)
    # Only loopback traffic: the server listens on every address, the test talks to 127.0.0.1.
    with running_server(url, *args) as base_url:
        status = httpx.get(f"{base_url}/v1/domains").status_code
    assert status == (200 if guard == "--insecure" else 401)
