"""kill -9 in the middle of `priorstore import`: the copy refuses reads until it is whole, and
the resumed copy's past priors equal the original's.

An import that keeps an export's versions lands in batches that each commit. Reads of a copy
whose ledger is still filling in built checkpoints from the partial ledger and served them as
immutable; after a kill -9 and a resume, 34 past snapshots were wrong for good and `verify`
failed. The import here is a real process, killed with SIGKILL while its batches land.
"""

import json
import os
import signal
import subprocess
import time
import uuid
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from priorstore.app import create_app
from priorstore.settings import Settings

from ..support import PRIORSTORE, past_snapshots, verify_cli

N = 6000  # contributions: six batches of the import
#: The versions whose plain and filtered snapshots are compared with the original's.
SAMPLED = (0, 1, 999, 1000, 1001, 2500, 3999, 5000, N - 1, N)


def _export(tmp_path: Path) -> Path:
    """An export of N contributions (a few real deltas, each given again with its own uid
    and the next version), tagged by task."""
    with TestClient(create_app(Settings(database_url=f"sqlite:///{tmp_path / 'source.sqlite'}"))) as http:
        http.post("/v1/domains", json={"name": "maze", "actions": list("NSEW"), "pseudocount": 1.0})
        for i in range(6):
            q = [[1.0 if a == (i + row) % 4 else 0.0 for a in range(4)] for row in range(3)]
            http.post("/v1/domains/maze/q-functions", json={"observations": [f"o{i}", "p", "q"], "q": q})
        document = http.get("/v1/domains/maze/export").json()
    seeds = document["contributions"]
    document["contributions"] = [
        {**seeds[i % len(seeds)], "uid": uuid.uuid4().hex, "version": i + 1, "tags": {"task": str(i % 3)}}
        for i in range(N)
    ]
    path = tmp_path / "export.json"
    path.write_text(json.dumps(document))
    return path


def _command(path: Path, database_url: str) -> list[str]:
    return [str(PRIORSTORE), "import", str(path), "--database-url", database_url]


def _import_all(path: Path, database_url: str) -> None:
    done = subprocess.run(_command(path, database_url), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr


def _ledger_size(database: Path) -> int:
    if not database.exists():
        return 0
    engine = create_engine(f"sqlite:///{database}")
    try:
        with engine.connect() as conn:
            return int(conn.execute(text("SELECT COUNT(*) FROM contributions")).scalar_one())
    except Exception:  # the schema is not there yet
        return 0
    finally:
        engine.dispose()


def _killed_mid_way(path: Path, tmp_path: Path) -> Path:
    """A store whose import was killed with some but not all of its batches in."""
    for attempt in range(8):
        database = tmp_path / f"copy-{attempt}.sqlite"
        process = subprocess.Popen(
            _command(path, f"sqlite:///{database}"),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        deadline = time.monotonic() + 120
        while process.poll() is None and time.monotonic() < deadline:
            if _ledger_size(database) > 0:  # at least one batch committed
                os.killpg(process.pid, signal.SIGKILL)
                break
            time.sleep(0.005)
        process.wait(timeout=30)
        if 0 < _ledger_size(database) < N:
            return database
    pytest.fail("no kill landed between the import's first and last batch in 8 attempts")


def test_a_killed_import_refuses_reads_then_resumes_to_the_originals_past(tmp_path: Path) -> None:
    path = _export(tmp_path)
    original_url = f"sqlite:///{tmp_path / 'original.sqlite'}"
    _import_all(path, original_url)

    database = _killed_mid_way(path, tmp_path)
    copy_url = f"sqlite:///{database}"
    settings = Settings(database_url=copy_url, checkpoint_every=1000)
    with TestClient(create_app(settings)) as http:
        for route, params in (("snapshot", {}), ("snapshot", {"as_of": 1000}), ("priors", {"obs": "p"})):
            refused = http.get(f"/v1/domains/maze/{route}", params=params)
            assert refused.status_code == 409, refused.text
            assert refused.json()["error"]["details"]["importing"] is True
    engine = create_engine(copy_url)
    with engine.connect() as conn:  # nothing was derived from the partial ledger
        assert conn.execute(text("SELECT COUNT(*) FROM checkpoints")).scalar_one() == 0
    engine.dispose()

    _import_all(path, copy_url)  # the resume
    with (
        TestClient(create_app(Settings(database_url=original_url, checkpoint_every=1000))) as first,
        TestClient(create_app(settings)) as copy,
    ):
        assert copy.get("/v1/domains/maze").json()["version"] == N
        assert past_snapshots(copy, "maze", SAMPLED) == past_snapshots(first, "maze", SAMPLED)
    assert verify_cli(copy_url).returncode == 0
