"""Files the CLI writes: never the store's own, never an existing one unless forced, never half.

A SQLite store is more than its file: `-wal` holds acknowledged writes not yet checkpointed,
and `-shm` and `-journal` its locks and rollback. Writing over any of them (directly or through
a symlink) destroys data, so targets are compared after resolving links.
"""

import os
from pathlib import Path

from ..settings import Settings
from .cli_errors import TargetRefused

SQLITE_COMPANIONS = ("", "-wal", "-shm", "-journal")


def store_files(database_url: str) -> set[Path]:
    """Every file of the SQLite store behind `database_url`, links resolved (none for PostgreSQL)."""
    path = Settings(database_url=database_url).sqlite_path()
    if path is None:
        return set()
    return {Path(f"{path.resolve()}{suffix}") for suffix in SQLITE_COMPANIONS}


def refuse_store_file(target: Path, database_url: str) -> None:
    if target.resolve() in store_files(database_url):
        raise TargetRefused(f"{target} is a file of the store itself; write somewhere else")


def check_target(target: Path, database_url: str, *, force: bool) -> None:
    """Refuse the store's files, a directory, and (unless forced) any existing file."""
    refuse_store_file(target, database_url)
    if target.is_dir():
        raise TargetRefused(f"{target} is a directory; give a file name")
    if (target.exists() or target.is_symlink()) and not force:
        raise TargetRefused(f"{target} exists; pass --force to replace it")


def write_atomically(target: Path, data: bytes) -> None:
    """Write to a temporary file beside `target`, then rename: a crash leaves the old file or
    the new one, and a symlink at `target` is replaced, not followed."""
    partial = target.with_name(f".{target.name}.partial-{os.getpid()}")
    try:
        with open(partial, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)
