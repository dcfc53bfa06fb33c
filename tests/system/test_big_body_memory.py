"""A server that has taken one big write takes the next in the memory it freed: the pieces of
the body do not fault in fresh pages on the event loop that answers the reads."""

import io
from pathlib import Path

import httpx
import numpy as np
from tests.support import Server

from priorstore.api.write_process import CHILD_BODY_BYTES

PAGE = 4096


def _minor_faults(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[7])


def test_big_writes_after_the_first_reuse_the_servers_freed_memory(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    buffer = io.BytesIO()
    np.savez(
        buffer,
        obs=np.array([f"k{i}" for i in rng.integers(0, 5_000, 50_000)]),
        q=rng.normal(size=(50_000, 4)),
    )
    body = buffer.getvalue()
    assert len(body) > 4 * CHILD_BODY_BYTES
    server = Server(f"sqlite:///{tmp_path / 'store.sqlite'}", tmp_path / "server.log")
    try:
        with httpx.Client(base_url=server.base_url, timeout=120) as http:
            assert http.post("/v1/domains", json={"name": "g", "actions": list("NSEW")}).status_code == 201

            def write() -> None:
                written = http.post(
                    "/v1/domains/g/q-functions", content=body, headers={"Content-Type": "application/x-npz"}
                )
                assert written.status_code == 201, written.text

            for _ in range(3):
                write()
            before = _minor_faults(server.process.pid)
            for _ in range(4):
                write()
            faults = (_minor_faults(server.process.pid) - before) / 4
        # Without keeping freed memory, each body faulted in about one page per 4 KiB it held.
        assert faults < len(body) / PAGE / 4, faults
    finally:
        server.kill()
