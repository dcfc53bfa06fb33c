"""A SQLite connection that went read-only is replaced, not kept: writes recover on their own.

`PRAGMA query_only` makes a real pooled connection answer writes with SQLITE_READONLY, as one
opened while the store's folder was read-only does once the folder is writable again.
"""

from pathlib import Path

from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.settings import Settings

Q = "/v1/domains/maze/q-functions"


def test_a_connection_that_turned_read_only_is_discarded(tmp_path: Path) -> None:
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'store.sqlite'}", access_log=False)
    with TestClient(create_app(settings)) as http:
        assert http.post("/v1/domains", json={"name": "maze", "actions": list("NSEW")}).status_code == 201
        engine = http.app.state.engine  # type: ignore[attr-defined]
        engine.dispose()
        with engine.connect() as conn:  # the pool's only connection from now on
            conn.exec_driver_sql("PRAGMA query_only=ON")
            conn.commit()
        first = http.post(Q, json={"observations": ["a"], "q": [[1, 0, 0, 0]]})
        assert first.status_code == 503 and first.json()["error"]["type"] == "unavailable"
        statuses = [
            http.post(Q, json={"observations": [f"k{i}"], "q": [[1, 0, 0, 0]]}).status_code for i in range(10)
        ]
        assert statuses == [201] * 10
        assert http.get("/readyz").status_code == 200
        assert http.get("/v1/domains/maze").json()["version"] == 10
