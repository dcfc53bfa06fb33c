"""The write process lives and dies with its server: a big write is counted through it, and a
server killed with SIGKILL (no shutdown code runs) leaves no process of it behind."""

import io
import os
import signal
import time
from pathlib import Path

import httpx
import numpy as np
from tests.support import Server

from priorstore.api.write_process import CHILD_BODY_BYTES


def _children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    """Running, not a zombie waiting for whoever inherited it to reap it."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_a_killed_server_leaves_no_write_process_behind(tmp_path: Path) -> None:
    server = Server(f"sqlite:///{tmp_path / 'store.sqlite'}", tmp_path / "server.log")
    try:
        rng = np.random.default_rng(0)
        buffer = io.BytesIO()
        np.savez(buffer, obs=np.array([f"k{i}" for i in range(20_000)]), q=rng.normal(size=(20_000, 4)))
        assert len(buffer.getvalue()) > CHILD_BODY_BYTES
        with httpx.Client(base_url=server.base_url, timeout=120) as http:
            assert http.post("/v1/domains", json={"name": "g", "actions": list("NSEW")}).status_code == 201
            written = http.post(
                "/v1/domains/g/q-functions",
                content=buffer.getvalue(),
                headers={"Content-Type": "application/x-npz"},
            )
            assert written.status_code == 201 and written.json()["n_rows"] == 20_000
            assert http.get("/v1/domains/g").json()["n_observations"] == 20_000
        children = _children(server.process.pid)
        assert children  # the write process (and multiprocessing's resource tracker)
        os.kill(server.process.pid, signal.SIGKILL)  # the server alone, not its process group
        server.process.wait(timeout=30)
        deadline = time.monotonic() + 20
        while any(map(_alive, children)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [child for child in children if _alive(child)]
    finally:
        server.kill()
