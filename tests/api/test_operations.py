"""What an operator watches: readiness, metrics after known traffic, request ids and logs."""

import json
import logging

import pytest
from alembic import command
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from priorstore.api.observe import ACCESS_LOGGER
from priorstore.app import create_app
from priorstore.settings import Settings
from priorstore.store.migrate import alembic_config

from ..support import PG_ADMIN_URL, free_port, new_postgres_database


def _sample(page: str, name: str, **labels: str) -> float:
    """One sample's value from a Prometheus text page (0 when absent)."""
    wanted = ",".join(f'{k}="{v}"' for k, v in labels.items())
    prefix = f"{name}{{{wanted}}} " if labels else f"{name} "
    for line in page.splitlines():
        if line.startswith(prefix):
            return float(line.rsplit(" ", 1)[1])
    return 0.0


def test_metrics_count_a_known_sequence_of_requests(client):
    before = client.get("/metrics").text
    client.post("/v1/domains", json={"name": "maze", "actions": ["N", "S"]})
    for _ in range(3):
        client.post("/v1/domains/maze/q-functions", json={"observations": ["a", "b"], "q": [[1, 0], [0, 1]]})
    client.post("/v1/domains/maze/q-functions", json={"observations": ["a"], "q": [[1]]})  # 422
    client.delete("/v1/domains/maze/contributions/1")
    client.get("/v1/domains/nowhere")
    after = client.get("/metrics").text

    def delta(name: str, **labels: str) -> float:
        return _sample(after, name, **labels) - _sample(before, name, **labels)

    route = "/v1/domains/{name}/q-functions"
    assert delta("priorstore_http_requests_total", method="POST", route=route, status="201") == 3
    assert delta("priorstore_http_requests_total", method="POST", route=route, status="422") == 1
    assert (
        delta("priorstore_http_requests_total", method="GET", route="/v1/domains/{name}", status="404") == 1
    )
    assert delta("priorstore_http_request_duration_seconds_count", method="POST", route=route) == 4
    assert delta("priorstore_contributions_applied_total", kind="q_function") == 3
    assert delta("priorstore_contributions_retracted_total") == 1
    assert delta("priorstore_rows_ingested_total") == 6
    assert _sample(after, "priorstore_domain_version", domain="maze") == 4


def test_readyz_fails_when_the_database_goes_away():
    with new_postgres_database() as url, TestClient(create_app(Settings(database_url=url))) as http:
        assert http.get("/readyz").status_code == 200
        admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE "{url.rsplit("/", 1)[1]}" WITH (FORCE)'))
        admin.dispose()
        answer = http.get("/readyz")
        assert answer.status_code == 503 and answer.json()["error"]["type"] == "unavailable"
        assert http.get("/healthz").status_code == 200
        failed = http.get("/v1/domains")
        assert failed.status_code == 503 and failed.headers["retry-after"] == "1"


def test_readyz_fails_on_an_unreachable_server():
    url = f"postgresql+psycopg://postgres@127.0.0.1:{free_port()}/test"
    with TestClient(create_app(Settings(database_url=url), migrate=False)) as http:
        assert http.get("/readyz").status_code == 503
        assert http.get("/healthz").json()["status"] == "ok"


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_readyz_fails_while_the_schema_is_behind_head(tmp_path, backend):
    def check(url: str) -> None:
        command.upgrade(alembic_config(url), "0001")
        with TestClient(create_app(Settings(database_url=url), migrate=False)) as http:
            answer = http.get("/readyz")
            assert answer.status_code == 503
            assert answer.json()["error"]["details"]["current"] == "0001"
        command.upgrade(alembic_config(url), "head")
        with TestClient(create_app(Settings(database_url=url), migrate=False)) as http:
            assert http.get("/readyz").status_code == 200

    if backend == "sqlite":
        check(f"sqlite:///{tmp_path / 'old.sqlite'}")
    else:
        with new_postgres_database(migrated=False) as url:
            check(url)


def test_every_request_is_one_json_log_line_with_its_request_id(client, caplog):
    logging.getLogger(ACCESS_LOGGER).addHandler(caplog.handler)
    try:
        given = client.get(
            "/v1/domains", headers={"X-Request-ID": "trace-42", "Authorization": "Bearer ps_x_y"}
        )
        made = client.post("/v1/domains", json={"name": "secret-body", "actions": ["a", "b"]})
    finally:
        logging.getLogger(ACCESS_LOGGER).removeHandler(caplog.handler)
    assert given.headers["x-request-id"] == "trace-42"
    assert len(made.headers["x-request-id"]) == 32
    records = [r for r in caplog.records if r.name == ACCESS_LOGGER]
    fields = [r.fields for r in records]  # type: ignore[attr-defined]
    assert [f["request_id"] for f in fields] == ["trace-42", made.headers["x-request-id"]]
    assert fields[1]["route"] == "/v1/domains" and fields[1]["status"] == 201
    assert fields[1]["duration_ms"] >= 0
    lines = [logging.getLogger(ACCESS_LOGGER).handlers[0].format(r) for r in records]
    assert all(json.loads(line)["message"] == "request" for line in lines)
    assert not any("ps_x_y" in line or "secret-body" in line for line in lines)
