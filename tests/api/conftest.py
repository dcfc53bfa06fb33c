"""Fixtures the decayed look-up tests share."""

import pytest
from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.settings import Settings


@pytest.fixture
def uncached_store(database_url):
    """The app with its snapshot cache off: every read is computed afresh."""
    with TestClient(create_app(Settings(database_url=database_url, snapshot_cache_bytes=0))) as http:
        yield http


@pytest.fixture
def lane_runs(uncached_store, monkeypatch):
    """The keys of the reads that took the history reads' lane."""
    lane = uncached_store.app.state.read_lane
    runs: list = []
    run = lane.run

    async def counted(domain, key, work):
        runs.append(key)
        return await run(domain, key, work)

    monkeypatch.setattr(lane, "run", counted)
    return runs
