"""Run Alembic from the service: `serve` and `migrate` bring the schema to head.

Alembic's commands are imported by the functions that use them: a command that only reads
the revision (`keys list`, `verify`) does not load them.
"""

from pathlib import Path
from typing import TYPE_CHECKING

from .db import ensure_sqlite_directory

VERSION_TABLE = "alembic_version"  # Alembic's default, which env.py keeps

if TYPE_CHECKING:
    from alembic.config import Config
    from sqlalchemy import Engine


def migrations_dir() -> Path:
    """Installed wheels carry the migrations inside the package; a checkout has them at the top."""
    package = Path(__file__).resolve().parents[1]
    for candidate in (package / "migrations", package.parents[1] / "migrations"):
        if (candidate / "env.py").exists():
            return candidate
    raise FileNotFoundError("the Alembic migrations directory was not found")


def alembic_config(database_url: str) -> "Config":
    from alembic.config import Config

    config = Config()
    config.set_main_option("script_location", str(migrations_dir()))
    config.set_main_option("sqlalchemy.url", database_url.replace("%", "%%"))
    return config


def upgrade_to_head(database_url: str) -> None:
    from alembic import command

    ensure_sqlite_directory(database_url)
    command.upgrade(alembic_config(database_url), "head")


def head_revision(database_url: str) -> str | None:
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(alembic_config(database_url)).get_current_head()


def current_revision(engine: "Engine") -> str | None:
    """The revision Alembic recorded (None on a database without the schema), read with one
    query: Alembic's MigrationContext costs 0.2 s of imports to every command that reads it."""
    from sqlalchemy import inspect, text

    with engine.connect() as conn:
        if not inspect(conn).has_table(VERSION_TABLE):
            return None
        return conn.execute(text(f"SELECT version_num FROM {VERSION_TABLE}")).scalar_one_or_none()
