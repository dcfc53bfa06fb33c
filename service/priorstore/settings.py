"""Service settings: one pydantic-settings class, validated at start-up."""

import os
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_DATABASE_URL = "sqlite:///./data/priorstore.sqlite"


def default_database_url() -> str:
    """`$PRIORSTORE_HOME/priorstore.sqlite` when PRIORSTORE_HOME is set, so every command finds
    one store wherever it runs; otherwise `./data/priorstore.sqlite` under the current folder."""
    home = os.environ.get("PRIORSTORE_HOME")
    if home:
        return f"sqlite:///{Path(home).expanduser().resolve() / 'priorstore.sqlite'}"
    return DEFAULT_DATABASE_URL


class Settings(BaseSettings):
    """Everything the service can be configured with; env vars are upper-case names."""

    model_config = SettingsConfigDict(env_prefix="", extra="ignore")

    database_url: str = Field(default_factory=default_database_url)
    max_body_bytes: int = Field(64 * 1024 * 1024, gt=0)
    max_url_bytes: int = Field(8192, ge=256)
    max_header_bytes: int = Field(16384, ge=1024)
    body_read_timeout_seconds: float = Field(30.0, gt=0)
    # The whole body, however it trickles in (the gap between its parts is bounded above).
    body_total_timeout_seconds: float = Field(120.0, gt=0)
    header_read_timeout_seconds: float = Field(10.0, gt=0)
    max_rows_per_submission: int = Field(5_000_000, gt=0)
    max_key_length: int = Field(512, gt=0, le=512)  # the column is VARCHAR(512)
    max_actions: int = Field(1024, ge=2)
    max_query_keys: int = Field(100_000, gt=0)
    # A counts checkpoint every this many versions: a past prior replays at most this many.
    checkpoint_every: int = Field(1000, gt=0)
    sqlite_busy_timeout_ms: int = Field(60_000, gt=0)
    # Past and filtered reads (as_of, exclude, exclude_tag, only_tag) running at once in a
    # process, and per domain; one more is answered 503 with Retry-After (`read_lane`).
    history_reads: int = Field(4, gt=0)
    history_reads_per_domain: int = Field(2, gt=0)
    require_auth: bool = False
    # With auth on, /metrics takes an unscoped key or `Authorization: Bearer <metrics_token>`.
    metrics_token: str | None = Field(None, min_length=16)
    auth_cache_seconds: float = Field(1.0, ge=0)
    # Encoded snapshots kept per process, by ETag (a body larger than this is not kept).
    snapshot_cache_bytes: int = Field(64 * 1024 * 1024, ge=0)
    access_log: bool = True
    workers: int = Field(1, ge=1)  # set by `serve --workers`, reported by /v1/info

    @field_validator("database_url")
    @classmethod
    def _known_backend(cls, url: str) -> str:
        if not url.startswith(("sqlite", "postgresql")):
            raise ValueError("DATABASE_URL must be a sqlite:// or postgresql+psycopg:// URL")
        return url

    def sqlite_path(self) -> Path | None:
        """The file behind a SQLite URL (None for PostgreSQL or in-memory)."""
        if not self.database_url.startswith("sqlite"):
            return None
        path = self.database_url.split("///", 1)[1] if "///" in self.database_url else ""
        return Path(path) if path and path != ":memory:" else None
