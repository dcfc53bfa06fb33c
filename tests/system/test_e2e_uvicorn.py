"""The store through a real uvicorn process and a real SQLite file, across a restart."""

import httpx

from ..support import PRIORSTORE, free_port, running_process, running_server


def test_counts_survive_a_restart(tmp_path):
    database_url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    port = free_port()
    with running_server(database_url, port=port) as base_url, httpx.Client(base_url=base_url) as http:
        assert (
            http.post(
                "/v1/domains", json={"name": "maze", "actions": ["N", "S", "E", "W"], "pseudocount": 1.0}
            ).status_code
            == 201
        )
        submitted = http.post(
            "/v1/domains/maze/q-functions",
            json={"observations": ["o1", "o2", "o1"], "q": [[0, 1, 0, 0], [0, 0, 2, 2], [3, 0, 0, 0]]},
            headers={"Idempotency-Key": "first"},
        )
        assert submitted.status_code == 201
        priors = http.post(
            "/v1/domains/maze/priors/query", json={"observations": ["o1", "o2"], "mode": "alpha"}
        )
        assert priors.json()["priors"] == [[2, 2, 1, 1], [1, 1, 1.5, 1.5]]
        snapshot = http.get("/v1/domains/maze/snapshot")
        etag = snapshot.headers["etag"]
        assert http.get("/v1/domains/maze/snapshot", headers={"If-None-Match": etag}).status_code == 304

    with running_server(database_url, port=port) as base_url, httpx.Client(base_url=base_url) as http:
        again = http.get("/v1/domains/maze/snapshot")
        assert again.headers["etag"] == etag
        assert again.json()["alpha"] == snapshot.json()["alpha"]
        assert http.get("/v1/domains/maze/snapshot", headers={"If-None-Match": etag}).status_code == 304
        replay = http.post(
            "/v1/domains/maze/q-functions",
            json={"observations": ["o1", "o2", "o1"], "q": [[0, 1, 0, 0], [0, 0, 2, 2], [3, 0, 0, 0]]},
            headers={"Idempotency-Key": "first"},
        )
        assert replay.json()["id"] == submitted.json()["id"]
        assert http.get("/v1/domains/maze").json()["version"] == 1


def test_serve_with_no_options_keeps_its_store_under_data(tmp_path, monkeypatch):
    """What `make run` does on a fresh checkout: no ./data/ yet, the default SQLite URL."""
    monkeypatch.delenv("DATABASE_URL", raising=False)
    port = free_port()
    base_url = f"http://127.0.0.1:{port}"
    with running_process([str(PRIORSTORE), "serve", "--port", str(port)], base_url, cwd=tmp_path):
        answer = httpx.post(f"{base_url}/v1/domains", json={"name": "maze", "actions": ["N", "S"]})
        assert answer.status_code == 201
    assert (tmp_path / "data" / "priorstore.sqlite").exists()
