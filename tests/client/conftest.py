"""Fixtures the SDK's sync and async tests share."""

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from actionpriors.client import PriorClient
from priorstore.app import create_app
from priorstore.settings import Settings
from priorstore.store import api_keys

ACTIONS = ["N", "S", "E", "W"]


@pytest.fixture
def secured(tmp_path) -> Iterator[tuple[TestClient, dict[str, str]]]:
    """A store that demands keys, with a domain made by its admin, and a key per role."""
    settings = Settings(database_url=f"sqlite:///{tmp_path / 's.sqlite'}", require_auth=True)
    with TestClient(create_app(settings)) as http:
        engine = http.app.state.engine  # type: ignore[attr-defined]
        made = {role: api_keys.create(engine, role)[0] for role in ("admin", "writer", "reader")}
        PriorClient(http_client=http, api_key=made["admin"]).create_domain("maze", ACTIONS)
        yield http, made
