"""A worker that forwards the dashboard to its own process (`UI_SOCKET`) answers 503, in the
API's error shape, while that process does not answer, and the API goes on meanwhile."""

from fastapi.testclient import TestClient

from priorstore.api import ui_forward
from priorstore.app import create_app
from priorstore.settings import Settings


def test_a_dashboard_that_does_not_answer_is_a_503_and_the_api_answers(tmp_path, monkeypatch):
    monkeypatch.setattr(ui_forward, "START_WAIT_SECONDS", 0.3)
    database = f"sqlite:///{tmp_path / 's.sqlite'}"
    settings = Settings(database_url=database, ui_socket=str(tmp_path / "no.sock"))
    with TestClient(create_app(settings)) as http:
        for path in ("/ui", "/ui/domains/maze", "/"):
            page = http.get(path, follow_redirects=False)
            assert page.status_code == 503, path
            assert page.json()["error"]["type"] == "unavailable" and page.headers["retry-after"]
        assert http.get("/healthz").status_code == 200
        assert http.post("/v1/domains", json={"name": "maze", "actions": ["a", "b"]}).status_code == 201
