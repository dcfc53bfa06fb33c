"""Backup and restore of a SQLite store with sqlite3's online backup API.

`backup` copies a live store while it keeps serving: the copy is taken in one step, inside one
read transaction, so it is one consistent state (WAL readers do not block writers, so writes
go on meanwhile and are simply not in the copy). The copy is written to a temporary file,
checked, made a self-contained single file (journal_mode=DELETE) and only then renamed onto
PATH, so a crash never leaves a half-written backup under that name.

`restore` first copies the backup beside the target, migrates that copy to head (a backup
taken before a migration comes back usable) and verifies its counts against its ledger; only
a copy that verifies is copied into the target, with the same API, which takes the target's
write lock for the copy: a reader of the target sees the old state or the new one, never a
mix. It refuses a target that holds data unless forced.

PostgreSQL has its own tools for this: pg_dump and pg_restore.
"""

import os
import sqlite3
from dataclasses import dataclass, replace
from pathlib import Path

from ..settings import Settings
from .cli_errors import NoSuchFile, Refused, TargetRefused
from .store_files import check_target, store_files

STORE_TABLES = ("domains", "contributions", "api_keys")
POSTGRES_HINT = (
    "backup and restore here are for SQLite stores; for PostgreSQL use pg_dump and pg_restore "
    "(e.g. `pg_dump -Fc -f store.dump DBNAME`, then `pg_restore --clean --if-exists -d DBNAME store.dump`)"
)


class BackupError(Refused):
    """A backup or restore that was refused or failed; the message says why."""


@dataclass(frozen=True)
class StoreSummary:
    """What a store file holds: enough to report, and to tell an empty target from a full one."""

    path: Path
    size_bytes: int
    domains: int
    contributions: int
    api_keys: int

    @property
    def empty(self) -> bool:
        return self.domains == 0 and self.contributions == 0 and self.api_keys == 0

    @property
    def contents(self) -> str:
        """What it holds, as a report says it: "1 domain, 3 contributions and 0 API keys"."""
        domains, contributions = counted(self.domains, "domain"), counted(self.contributions, "contribution")
        return f"{domains}, {contributions} and {counted(self.api_keys, 'API key')}"


def counted(count: int, noun: str) -> str:
    return f"{count} {noun}" if count == 1 else f"{count} {noun}s"


def _sqlite_file(database_url: str) -> Path:
    if not database_url.startswith("sqlite"):
        raise BackupError(POSTGRES_HINT)
    path = Settings(database_url=database_url).sqlite_path()
    if path is None:
        raise BackupError("an in-memory SQLite database cannot be backed up or restored")
    return path


def _connect(path: Path, *, read_only: bool = False) -> sqlite3.Connection:
    if read_only:
        return sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True, timeout=60)
    return sqlite3.connect(path, timeout=60)


def _count_rows(conn: sqlite3.Connection) -> dict[str, int]:
    present = {
        row[0] for row in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'").fetchall()
    }
    return {
        table: conn.execute(f"SELECT count(*) FROM {table}").fetchone()[0] if table in present else 0
        for table in STORE_TABLES
    }


def _summary(conn: sqlite3.Connection, path: Path) -> StoreSummary:
    rows = _count_rows(conn)
    size = path.stat().st_size if path.exists() else 0
    return StoreSummary(path, size, rows["domains"], rows["contributions"], rows["api_keys"])


def _check_store(conn: sqlite3.Connection, what: str) -> None:
    """Refuse a file that is not a sound priorstore database."""
    try:
        verdict = conn.execute("PRAGMA integrity_check").fetchone()[0]
        tables = {row[0] for row in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    except sqlite3.DatabaseError as exc:
        raise BackupError(f"{what} is not a SQLite database: {exc}") from None
    if verdict != "ok":
        raise BackupError(f"{what} failed SQLite's integrity check: {verdict}")
    missing = {"alembic_version", *STORE_TABLES} - tables
    if missing:
        raise BackupError(f"{what} is not a priorstore database (no table {', '.join(sorted(missing))})")


def backup(database_url: str, destination: Path, *, force: bool = False) -> StoreSummary:
    """Copy the live store behind `database_url` to `destination`, consistently, in one step."""
    source_path = _sqlite_file(database_url)
    if not source_path.exists():
        raise NoSuchFile(f"there is no store at {source_path}")
    destination = Path(destination)
    check_target(destination, database_url, force=force)  # never the store's -wal: it holds writes
    destination.parent.mkdir(parents=True, exist_ok=True)
    partial = destination.with_name(f".{destination.name}.partial-{os.getpid()}")
    partial.unlink(missing_ok=True)
    try:
        source = _connect(source_path)
        try:
            _check_store(source, f"the store at {source_path}")
            target = sqlite3.connect(partial)
            try:
                source.backup(target)  # pages=-1: one step, one read transaction, one state
                target.execute("PRAGMA journal_mode=DELETE")  # one self-contained file
                _check_store(target, "the copy")
                summary = _summary(target, partial)
            finally:
                target.close()
        finally:
            source.close()
        with open(partial, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(partial, destination)
    finally:
        partial.unlink(missing_ok=True)
    return replace(summary, path=destination, size_bytes=destination.stat().st_size)


def _staged_copy(backup_conn: sqlite3.Connection, staged: Path) -> None:
    """Copy the backup beside the target, migrate it to head and verify its counts there, so
    a backup that would not verify is refused before anything of the target is replaced.
    Each domain of the copy gets a new epoch: its versions may repeat ones the target served
    with other counts, and a server running on the target must never answer them under an
    old ETag (or from a cache keyed by one)."""
    from ..store.db import make_engine, write_transaction
    from ..store.domains import renew_all_epochs
    from ..store.migrate import upgrade_to_head
    from .verify import check_all

    staging = sqlite3.connect(staged)
    try:
        backup_conn.backup(staging)
    finally:
        staging.close()
    url = f"sqlite:///{staged}"
    upgrade_to_head(url)
    engine = make_engine(url)
    try:
        failed = [check.domain for check in check_all(engine) if not check.ok]
        if not failed:
            with write_transaction(engine) as conn:
                renew_all_epochs(conn)
    finally:
        engine.dispose()
    if failed:
        raise BackupError(
            f"the backup does not verify (counts differ from the ledger in {', '.join(failed)}); "
            "nothing was replaced"
        )


def restore(source: Path, database_url: str, *, force: bool = False) -> StoreSummary:
    """Bring a backup back into the database behind `database_url`, verified before it lands."""
    target_path = _sqlite_file(database_url)
    source = Path(source)
    if not source.is_file():
        raise NoSuchFile(f"there is no backup at {source}")
    if source.resolve() in store_files(database_url):
        raise TargetRefused("the backup and the store are the same file")
    target_path.parent.mkdir(parents=True, exist_ok=True)
    staged = target_path.with_name(f".{target_path.name}.restore-{os.getpid()}")
    backup_conn = _connect(source, read_only=True)
    try:
        _check_store(backup_conn, f"the backup {source}")
        target = _connect(target_path)
        try:
            existing = _summary(target, target_path)
            if not existing.empty and not force:
                raise TargetRefused(
                    f"the store at {target_path} is not empty ({existing.contents}); "
                    "pass --force to replace it with the backup"
                )
            _staged_copy(backup_conn, staged)
            verified = _connect(staged)
            try:
                verified.backup(target)  # under the target's write lock: old state or new, never a mix
            finally:
                verified.close()
            target.execute("PRAGMA journal_mode=WAL")
        finally:
            target.close()
    finally:
        backup_conn.close()
        for companion in store_files(f"sqlite:///{staged}"):
            companion.unlink(missing_ok=True)
    target = _connect(target_path)
    try:
        return _summary(target, target_path)
    finally:
        target.close()
