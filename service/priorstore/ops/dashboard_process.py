"""The dashboard in a process of its own, beside the API's workers.

A big domain's first page loads its whole counts table and summarises every observation,
seconds of work that, inside a worker, would hold the GIL the worker's learners wait on. So
`priorstore serve` starts one dashboard process (whatever the number of workers), which
loads every domain in the background and answers the pages on a Unix socket; the workers
forward `/ui` to it (`api.ui_forward`). It runs as `SCHED_IDLE`, on the CPU the API leaves
idle. It is started again if it dies, and exits with the server.

Run as `python -m priorstore.ops.dashboard_process SOCKET` (by `Dashboard` only).
"""

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

#: How long a dashboard process that ended is waited for before the next one starts.
RESTART_SECONDS = 1.0
#: How long the dashboard process gets to finish at shutdown.
STOP_SECONDS = 10.0


class Dashboard:
    """The one dashboard process of a `priorstore serve`, kept running until `stop`."""

    def __init__(self) -> None:
        self._folder = tempfile.mkdtemp(prefix="priorstore-dashboard-")
        self.socket_path = str(Path(self._folder) / "dashboard.sock")
        self._process: subprocess.Popen[bytes] | None = None
        self._stopping = threading.Event()
        self._lock = threading.Lock()
        self._watcher = threading.Thread(target=self._keep_running, name="dashboard", daemon=True)

    def start(self) -> None:
        self._process = self._spawn()
        self._watcher.start()

    def stop(self) -> None:
        with self._lock:  # no new process starts after this
            self._stopping.set()
            process = self._process
        if process is not None and process.poll() is None:
            process.terminate()
            try:
                process.wait(STOP_SECONDS)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        shutil.rmtree(self._folder, ignore_errors=True)

    def _spawn(self) -> "subprocess.Popen[bytes]":
        env = {key: value for key, value in os.environ.items() if key != "PROMETHEUS_MULTIPROC_DIR"}
        env["ACCESS_LOG"] = "false"  # the workers log every page they forward
        env["PRIORSTORE_SERVER_PID"] = str(os.getpid())
        command = [sys.executable, "-m", __name__, self.socket_path]
        # A session of its own: a terminal's Ctrl-C reaches the server, which stops it.
        return subprocess.Popen(command, env=env, start_new_session=True)

    def _keep_running(self) -> None:
        while not self._stopping.is_set():
            assert self._process is not None
            self._process.wait()
            if self._stopping.wait(RESTART_SECONDS):
                return
            with self._lock:
                if self._stopping.is_set():
                    return
                Path(self.socket_path).unlink(missing_ok=True)
                self._process = self._spawn()


def clean_up_on_signals(clean_up: Callable[[], None]) -> None:
    """On SIGTERM or SIGINT, `clean_up()`, then end by that signal as if it had not been
    caught. uvicorn handles both while it serves, then raises the one it stopped for again:
    this runs then, after its shutdown."""

    def leave(signum: int, _: object) -> None:
        clean_up()
        signal.signal(signum, signal.SIG_DFL)
        signal.raise_signal(signum)

    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, leave)


def _yield_the_cores() -> None:
    """`SCHED_IDLE`: the dashboard runs on what the API, its writes and everything else on the
    machine leave idle (at `nice` 10 it still took a tenth of a busy core, and following a
    domain's stream of big writes doubled a worker's p99 while a writer streamed)."""
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            return
        except OSError:
            pass
    os.nice(19)


def _exit_with_server(server_pid: int) -> None:
    """A server killed outright (SIGKILL) cannot stop its dashboard: it stops itself."""
    while os.getppid() == server_pid:
        time.sleep(1.0)
    os.kill(os.getpid(), signal.SIGTERM)


def _log_level(server_level: str) -> str:
    """At the server's `info`, its own start and stop lines (a second "Started server process",
    a unix socket) would read as a second server to start: they show from `debug`."""
    return "warning" if server_level.lower() == "info" else server_level


def main(socket_path: str) -> None:
    import uvicorn

    _yield_the_cores()
    server_pid = int(os.environ.get("PRIORSTORE_SERVER_PID", os.getppid()))
    threading.Thread(target=_exit_with_server, args=(server_pid,), daemon=True).start()

    def clean_up() -> None:
        if os.getppid() != server_pid:  # nobody is left to clear its folder
            shutil.rmtree(Path(socket_path).parent, ignore_errors=True)

    clean_up_on_signals(clean_up)
    try:
        uvicorn.run(
            "priorstore.app:create_dashboard_app",
            factory=True,
            uds=socket_path,
            workers=1,
            log_level=_log_level(os.environ.get("LOG_LEVEL", "info")),
            access_log=False,
            proxy_headers=True,
            forwarded_allow_ips="*",  # only the workers reach its socket: their X-Forwarded-Proto holds
        )
    finally:
        clean_up()


if __name__ == "__main__":
    main(sys.argv[1])
