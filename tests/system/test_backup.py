"""`priorstore backup` of a live SQLite store while writes go on, and `priorstore restore`.

A backup taken mid-stream must be one consistent state: its ledger is a prefix of the live
ledger, holding at least everything acknowledged before the backup began, its version equals
its number of contributions, and verify passes on it. A backup taken once the writes are done,
restored, must equal the live store in every count, every ledger row and every key.
"""

import os
import sqlite3
import subprocess
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from actionpriors.client import PriorClient
from actionpriors.remote import RemotePrior
from priorstore.ops import cli_errors

from ..support import PRIORSTORE, Server, all_contributions, cli_in_process, contributions_in_file, verify_cli

DOMAIN = "maze"
TABLES = {
    "domains": "id",
    "counts": "domain_id, obs_key, action",
    "contributions": "id",
    "api_keys": "id",
    "alembic_version": "version_num",
}


def priorstore(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(PRIORSTORE), *args], capture_output=True, text=True, timeout=120)


def rows(path: Path) -> dict[str, list[tuple]]:
    """Every row of every table of a store file, in a fixed order; a domain's epoch is left
    out (a restore gives each domain a new one, so that no ETag names two bodies)."""
    with sqlite3.connect(path) as conn:
        found = {}
        for table, order in TABLES.items():
            columns = [row[1] for row in conn.execute(f"PRAGMA table_info({table})") if row[1] != "epoch"]
            found[table] = conn.execute(
                f"SELECT {', '.join(columns)} FROM {table} ORDER BY {order}"
            ).fetchall()
        return found


class Writer(threading.Thread):
    """Writes until told to stop (at most 5000 times)."""

    def __init__(self, base_url: str) -> None:
        super().__init__(daemon=True)
        self.base_url = base_url
        self.acknowledged: list[str] = []
        self.refused: list[str] = []
        self.stop = threading.Event()

    def run(self) -> None:
        with httpx.Client(base_url=self.base_url, timeout=60) as http:
            for i in range(5000):
                if self.stop.is_set():
                    return
                body = {
                    "observations": [f"o{(i * 7 + j) % 101}" for j in range(50)],
                    "q": [[float((i + j) % 4 == a) for a in range(4)] for j in range(50)],
                    "label": f"c{i}",
                }
                response = http.post(
                    f"/v1/domains/{DOMAIN}/q-functions", json=body, headers={"Idempotency-Key": f"c{i}"}
                )
                if response.status_code != 201:
                    self.refused.append(response.text)
                    return
                self.acknowledged.append(f"c{i}")


@pytest.fixture
def live(tmp_path: Path):  # type: ignore[no-untyped-def]
    store = tmp_path / "live.sqlite"
    server = Server(f"sqlite:///{store}", tmp_path / "server.log")
    with httpx.Client(base_url=server.base_url) as http:
        assert (
            http.post(
                "/v1/domains", json={"name": DOMAIN, "actions": list("NSEW"), "pseudocount": 1.0}
            ).status_code
            == 201
        )
    yield store, server
    server.stop()


def test_backup_during_writes_is_consistent_and_restores_every_count(live, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    store, server = live
    live_url = f"sqlite:///{store}"
    writer = Writer(server.base_url)
    writer.start()
    while len(writer.acknowledged) < 50 and writer.is_alive():
        time.sleep(0.01)
    acknowledged_before = list(writer.acknowledged)
    taken = priorstore("backup", str(tmp_path / "mid.sqlite"), "--database-url", live_url)
    assert taken.returncode == 0, taken.stderr
    after_backup = len(writer.acknowledged)
    while len(writer.acknowledged) < after_backup + 20 and writer.is_alive():  # writes go on
        time.sleep(0.01)
    writer.stop.set()
    writer.join(timeout=120)
    assert writer.refused == []

    restored = tmp_path / "restored.sqlite"
    restored_url = f"sqlite:///{restored}"
    brought_back = priorstore("restore", str(tmp_path / "mid.sqlite"), "--database-url", restored_url)
    assert brought_back.returncode == 0, brought_back.stderr
    assert "verify: ok" in brought_back.stdout
    with httpx.Client(base_url=server.base_url) as http:
        live_ledger = all_contributions(http, DOMAIN)
    mid = rows(restored)
    with sqlite3.connect(restored) as conn:
        mid_ledger = conn.execute("SELECT id, label FROM contributions ORDER BY id").fetchall()
    assert set(acknowledged_before) <= {label for _, label in mid_ledger}
    assert mid_ledger == [(c["id"], c["label"]) for c in live_ledger[: len(mid_ledger)]]  # a prefix
    assert len(mid_ledger) < len(live_ledger)
    with sqlite3.connect(restored) as conn:
        (version,) = conn.execute("SELECT version FROM domains").fetchone()
    assert version == len(mid_ledger)  # one state: the version and the ledger agree
    assert verify_cli(restored_url).returncode == 0

    # Once the writes are done, a backup restored over the first one equals the live store.
    final = tmp_path / "final.sqlite"
    assert priorstore("backup", str(final), "--database-url", live_url).returncode == 0
    refused = priorstore("restore", str(final), "--database-url", restored_url)
    assert refused.returncode == cli_errors.EXIT_TARGET_REFUSED and "--force" in refused.stderr
    assert rows(restored) == mid  # the refused restore left the target alone
    forced = priorstore("restore", str(final), "--force", "--database-url", restored_url)
    assert forced.returncode == 0, forced.stderr
    assert rows(restored) == rows(store)
    assert len(rows(restored)["contributions"]) == len(writer.acknowledged)

    with httpx.Client(base_url=server.base_url) as http:
        live_snapshot = http.get(f"/v1/domains/{DOMAIN}/snapshot").json()
    copy = Server(restored_url, tmp_path / "copy.log")
    with httpx.Client(base_url=copy.base_url) as http:
        copy_snapshot = http.get(f"/v1/domains/{DOMAIN}/snapshot").json()
    copy.stop()
    assert copy_snapshot == live_snapshot


def test_backup_and_restore_refuse_what_they_cannot_do_safely(live, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    store, _ = live
    url = f"sqlite:///{store}"
    copy = tmp_path / "copy.sqlite"
    assert priorstore("backup", str(copy), "--database-url", url).returncode == 0
    again = priorstore("backup", str(copy), "--database-url", url)
    assert again.returncode == cli_errors.EXIT_TARGET_REFUSED and "--force" in again.stderr
    assert priorstore("backup", str(copy), "--force", "--database-url", url).returncode == 0

    postgres = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
    for command in (["backup", str(tmp_path / "pg.sqlite")], ["restore", str(copy)]):
        answer = priorstore(*command, "--database-url", postgres)
        assert answer.returncode == 1
        assert "pg_dump" in answer.stderr and "pg_restore" in answer.stderr

    target = f"sqlite:///{tmp_path / 'target.sqlite'}"
    missing = priorstore("restore", str(tmp_path / "nothing.sqlite"), "--database-url", target)
    assert missing.returncode == cli_errors.EXIT_NO_SUCH_FILE and "no backup" in missing.stderr
    not_a_store = tmp_path / "junk.sqlite"
    not_a_store.write_bytes(b"not a database at all" * 100)
    junk = priorstore("restore", str(not_a_store), "--database-url", target)
    assert junk.returncode == 1 and "not a SQLite database" in junk.stderr


def _write(http: httpx.Client, key: str, action: int) -> int:
    q = [[1.0 if a == action else 0.0 for a in range(4)]]
    response = http.post(f"/v1/domains/{DOMAIN}/q-functions", json={"observations": [key], "q": q})
    assert response.status_code == 201, response.text
    return int(response.json()["version"])


def test_a_restore_under_a_running_server_changes_every_tag_it_could_serve(live, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """A restore brings back versions the running server has served with other counts:
    version 4 was zz -> N, after the restore and a new write it is zz -> W. The server's
    snapshot cache and the old ETag served [2,1,1,1] for good, and a RemotePrior revalidated
    into a 304. The restore gives the store's domains new epochs, so every tag changes."""
    store, server = live
    url = f"sqlite:///{store}"
    with httpx.Client(base_url=server.base_url) as http, PriorClient(base_url=server.base_url) as sdk:
        for i in range(3):
            _write(http, f"k{i}", i)
        assert priorstore("backup", str(tmp_path / "b2.sqlite"), "--database-url", url).returncode == 0
        assert _write(http, "zz", 0) == 4
        prior = RemotePrior(sdk, DOMAIN)
        np.testing.assert_allclose(prior.probs("zz"), [0.4, 0.2, 0.2, 0.2])
        past = http.get(f"/v1/domains/{DOMAIN}/snapshot", params={"as_of": 4})
        assert past.status_code == 200  # cached by the server under its tag

        restored = priorstore("restore", str(tmp_path / "b2.sqlite"), "--force", "--database-url", url)
        assert restored.returncode == 0, restored.stderr
        assert _write(http, "zz", 3) == 4  # version 4 again, with other counts

        assert prior.refresh() is True  # new counts, not a 304
        assert prior.version == 4
        np.testing.assert_allclose(prior.probs("zz"), [0.2, 0.2, 0.2, 0.4])
        held = {"If-None-Match": past.headers["ETag"]}
        again = http.get(f"/v1/domains/{DOMAIN}/snapshot", params={"as_of": 4}, headers=held)
        assert again.status_code == 200 and again.headers["ETag"] != past.headers["ETag"]
        alpha = dict(zip(again.json()["observations"], again.json()["alpha"], strict=True))
        assert alpha["zz"] == [1, 1, 1, 2]
        looked_up = http.get(f"/v1/domains/{DOMAIN}/priors", params={"obs": "zz", "mode": "alpha"})
        assert looked_up.json()["priors"] == [[1, 1, 1, 2]]
    assert verify_cli(url).returncode == 0


def test_restore_refuses_a_backup_that_does_not_verify_before_replacing_anything(
    sqlite_store: tuple[Path, str], tmp_path: Path
) -> None:
    path, url = sqlite_store
    backup = tmp_path / "backup.sqlite"
    assert cli_in_process("backup", str(backup), "--database-url", url)[0] == 0
    with sqlite3.connect(backup) as conn:
        conn.execute("UPDATE counts SET count = count + 5")  # counts no longer match the ledger
    target = tmp_path / "target.sqlite"
    target_url = f"sqlite:///{target}"
    assert cli_in_process("restore", str(path), "--database-url", target_url)[0] == 0  # a sound one first
    before = contributions_in_file(target)
    code, stderr = cli_in_process("restore", str(backup), "--force", "--database-url", target_url)
    assert code == 1 and "does not verify" in stderr
    assert contributions_in_file(target) == before
    assert cli_in_process("verify", "--database-url", target_url)[0] == 0
    assert [p for p in os.listdir(tmp_path) if ".restore-" in p] == []
