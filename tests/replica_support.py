"""A real PostgreSQL streaming replica of the tests' primary, for the read-routing tests.

`Standby.create` copies the primary with `pg_basebackup -R` into a temporary data directory,
and starts it with `pg_ctl` on a free port, as the `postgres` user when the tests run as root
(PostgreSQL refuses to run as root). The primary must take replication connections from
127.0.0.1: `.ci/run` adds the pg_hba.conf line and reloads. A standby that cannot be made
fails the test that asked for it, with the reason: these tests are never skipped.
"""

import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from sqlalchemy import create_engine, make_url, text
from sqlalchemy.engine import Engine
from sqlalchemy.pool import NullPool

from actionpriors.embedded import free_port

from .pg_ready import PG_ADMIN_URL

#: The primary's settings a hot standby may not have below the primary's.
COPIED_SETTINGS = (
    "max_connections",
    "max_worker_processes",
    "max_wal_senders",
    "max_prepared_transactions",
    "max_locks_per_transaction",
)
START_TIMEOUT_SECONDS = 120
REPLICATION_HBA = "host replication all 127.0.0.1/32 trust"


class StandbyError(RuntimeError):
    """The standby could not be made or started: what to fix is in the message."""


def _admin() -> Engine:
    return create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT", poolclass=NullPool)


def _as_postgres(command: list[str]) -> list[str]:
    return ["runuser", "-u", "postgres", "--", *command] if os.geteuid() == 0 else command


def _run(command: list[str], what: str, timeout: float = START_TIMEOUT_SECONDS) -> None:
    done = subprocess.run(_as_postgres(command), capture_output=True, text=True, timeout=timeout)
    if done.returncode != 0:
        raise StandbyError(
            f"{what} failed ({done.returncode}): {(done.stderr or done.stdout).strip()[-800:]}"
        )


class Standby:
    """One hot standby: its URL for any database of the primary, and the faults the tests need
    (stopped, replay paused), each undone by `start` and `resume_replay`."""

    def __init__(self, directory: Path, port: int, bin_dir: Path) -> None:
        self.directory, self.port, self.bin_dir = directory, port, bin_dir
        self.data = directory / "data"

    @classmethod
    @contextmanager
    def create(cls) -> Iterator["Standby"]:
        admin = _admin()
        with admin.connect() as conn:
            major = int(conn.execute(text("SHOW server_version_num")).scalar_one()) // 10_000
            settings = {name: conn.execute(text(f"SHOW {name}")).scalar_one() for name in COPIED_SETTINGS}
            wal_level = conn.execute(text("SHOW wal_level")).scalar_one()
        admin.dispose()
        if wal_level not in ("replica", "logical"):
            raise StandbyError(f"the primary's wal_level is {wal_level}: a standby needs replica")
        bin_dir = Path(f"/usr/lib/postgresql/{major}/bin")
        directory = Path(tempfile.mkdtemp(prefix="priorstore-standby-"))
        if os.geteuid() == 0:
            shutil.chown(directory, "postgres")
        standby = cls(directory, free_port(), bin_dir)
        try:
            standby._base_backup()
            standby._configure(settings)
            standby.start()
            yield standby
        finally:
            standby.stop()
            shutil.rmtree(directory, ignore_errors=True)

    def _base_backup(self) -> None:
        primary = make_url(PG_ADMIN_URL)
        command = [str(self.bin_dir / "pg_basebackup"), "-h", primary.host or "127.0.0.1"]
        command += ["-p", str(primary.port or 5432), "-U", primary.username or "postgres"]
        try:
            _run([*command, "-D", str(self.data), "-R", "-X", "stream", "-c", "fast"], "pg_basebackup")
        except StandbyError as exc:
            raise StandbyError(
                f"{exc}. The primary needs `{REPLICATION_HBA}` in pg_hba.conf (then SELECT "
                "pg_reload_conf()) and max_wal_senders > 0; .ci/run sets both up"
            ) from exc

    def _configure(self, primary_settings: dict[str, str]) -> None:
        """Debian keeps the configuration outside the data directory: the standby gets its own."""
        lines = [
            f"port = {self.port}",
            "listen_addresses = '127.0.0.1'",
            f"unix_socket_directories = '{self.directory}'",
            "hot_standby = on",
            "fsync = off",  # a throw-away copy: start it fast
            "shared_buffers = 32MB",
            *(f"{name} = {value}" for name, value in primary_settings.items()),
        ]
        (self.data / "postgresql.conf").write_text("\n".join(lines) + "\n")
        (self.data / "pg_hba.conf").write_text("local all all trust\nhost all all 127.0.0.1/32 trust\n")
        (self.data / "pg_ident.conf").write_text("")
        if os.geteuid() == 0:
            for path in (
                self.data / "postgresql.conf",
                self.data / "pg_hba.conf",
                self.data / "pg_ident.conf",
            ):
                shutil.chown(path, "postgres")

    def url(self, primary_database_url: str) -> str:
        """The standby's URL for the database `primary_database_url` names."""
        return make_url(primary_database_url).set(port=self.port).render_as_string(hide_password=False)

    def start(self) -> None:
        log = self.directory / "standby.log"
        pg_ctl = str(self.bin_dir / "pg_ctl")
        timeout = str(START_TIMEOUT_SECONDS)
        _run([pg_ctl, "-D", str(self.data), "-l", str(log), "-w", "-t", timeout, "start"], "pg_ctl start")

    def stop(self) -> None:
        """An immediate stop: its connections break as in a crash."""
        if (self.data / "postmaster.pid").exists():
            _run(
                [str(self.bin_dir / "pg_ctl"), "-D", str(self.data), "-m", "immediate", "-w", "stop"], "stop"
            )

    def _sql(self, statement: str) -> object:
        engine = create_engine(self.url(PG_ADMIN_URL), isolation_level="AUTOCOMMIT", poolclass=NullPool)
        try:
            with engine.connect() as conn:
                return conn.execute(text(statement)).scalar()
        finally:
            engine.dispose()

    def pause_replay(self) -> None:
        self._sql("SELECT pg_wal_replay_pause()")

    def resume_replay(self) -> None:
        self._sql("SELECT pg_wal_replay_resume()")

    def wait_caught_up(self, timeout: float = 60) -> None:
        """Until the standby has replayed everything the primary has written so far."""
        admin = _admin()
        with admin.connect() as conn:
            target = conn.execute(text("SELECT pg_current_wal_lsn()")).scalar_one()
        admin.dispose()
        deadline = time.monotonic() + timeout
        query = f"SELECT pg_last_wal_replay_lsn() >= '{target}'::pg_lsn"
        while not self._sql(query):
            if time.monotonic() > deadline:
                raise StandbyError(f"the standby did not replay up to {target} in {timeout} s")
            time.sleep(0.05)
