"""Service settings: one pydantic-settings class, validated at start-up."""

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_DATABASE_URL = "sqlite:///./data/priorstore.sqlite"
# Every spelling of PostgreSQL; the one driver installed is psycopg 3.
POSTGRES_SCHEMES = ("postgres", "postgresql", "postgresql+psycopg")
SQLITE_URLS = "sqlite:///relative/path.sqlite or sqlite:////absolute/path.sqlite"
POSTGRES_URLS = "postgresql://USER@HOST:PORT/DB (postgres:// and postgresql+psycopg:// too)"


def default_database_url() -> str:
    """`$PRIORSTORE_HOME/priorstore.sqlite` when PRIORSTORE_HOME is set, so every command finds
    one store wherever it runs; otherwise `./data/priorstore.sqlite` under the current folder."""
    home = os.environ.get("PRIORSTORE_HOME")
    if home:
        return f"sqlite:///{Path(home).expanduser().resolve() / 'priorstore.sqlite'}"
    return DEFAULT_DATABASE_URL


def normalised_database_url(url: str) -> str:
    """The URL with PostgreSQL's spellings mapped onto the installed driver (psycopg 3), or a
    ValueError that says what is accepted; the URL itself is never repeated (it may hold a
    password)."""
    scheme, separator, rest = url.partition("://")
    if not separator and url.startswith("sqlite:"):
        raise ValueError(f"a SQLite URL has three slashes and a path: {SQLITE_URLS}")
    if not separator or not scheme:
        raise ValueError(f"not a database URL: use {SQLITE_URLS}, or {POSTGRES_URLS}")
    if scheme in POSTGRES_SCHEMES:
        return f"postgresql+psycopg://{rest}"
    if scheme == "sqlite":
        if rest and not rest.startswith("/"):
            raise ValueError(f"a SQLite URL has three slashes and a path: {SQLITE_URLS}")
        return url
    raise ValueError(f"{scheme}:// is not supported: use {SQLITE_URLS}, or {POSTGRES_URLS}")


class Settings(BaseSettings):
    """Everything the service can be configured with; env vars are upper-case names."""

    model_config = SettingsConfigDict(env_prefix="", extra="ignore")

    database_url: str = Field(default_factory=default_database_url)
    # PostgreSQL streaming replicas for snapshot, prior and history reads, comma-separated
    # (`store.replicas`); writes, and reads that must see a newer version, go to DATABASE_URL.
    read_database_url: str | None = None
    # A replica that failed to answer is left out of the rotation for this long.
    replica_down_seconds: float = Field(5.0, gt=0)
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
    # Whole counts tables kept per process for look-ups of many keys (`reads.hot_tables`); 0: none.
    hot_table_bytes: int = Field(128 * 1024 * 1024, ge=0)
    # `priorstore serve` draws the dashboard in a process of its own, beside the API's workers,
    # which forward /ui to it over the Unix socket named in `ui_socket` (`api.ui_forward`).
    ui_process: bool = True
    ui_socket: str | None = None
    # The dashboard loads every domain's live table in the background, not only those it was
    # asked about, so no first view waits on a load (`ui.keeper`). None: in a process of its
    # own, yes; in the API's (`UI_PROCESS=false`, or an app built in process), no.
    ui_preload: bool | None = None
    access_log: bool = True
    # Access lines: short text on a terminal (errors only, unless LOG_LEVEL=debug), JSON
    # otherwise; `json` or `text` chooses one everywhere.
    log_format: Literal["auto", "json", "text"] = "auto"
    log_level: Literal["debug", "info", "warning", "error"] = "info"  # uvicorn's lines too
    workers: int = Field(1, ge=1)  # set by `serve --workers`, reported by /v1/info

    @field_validator("database_url")
    @classmethod
    def _known_backend(cls, url: str) -> str:
        return normalised_database_url(url)

    @field_validator("read_database_url")
    @classmethod
    def _replicas_are_postgres(cls, urls: str | None) -> str | None:
        if urls is None or not urls.strip():
            return None
        normalised = [normalised_database_url(url.strip()) for url in urls.split(",")]
        if any(url.startswith("sqlite") for url in normalised):
            raise ValueError("READ_DATABASE_URL names PostgreSQL streaming replicas; SQLite has none")
        return ",".join(normalised)

    @model_validator(mode="after")
    def _replicas_need_a_postgres_primary(self) -> "Settings":
        if self.read_database_url and self.database_url.startswith("sqlite"):
            raise ValueError("READ_DATABASE_URL needs DATABASE_URL on PostgreSQL, the replicas' primary")
        return self

    def read_database_urls(self) -> list[str]:
        """The replicas' URLs, in the order given (none: every read goes to DATABASE_URL)."""
        return self.read_database_url.split(",") if self.read_database_url else []

    @field_validator("log_format", "log_level", mode="before")
    @classmethod
    def _lower_case(cls, value: object) -> object:
        return value.lower() if isinstance(value, str) else value

    def sqlite_path(self) -> Path | None:
        """The file behind a SQLite URL (None for PostgreSQL or in-memory)."""
        if not self.database_url.startswith("sqlite"):
            return None
        path = self.database_url.split("///", 1)[1] if "///" in self.database_url else ""
        return Path(path) if path and path != ":memory:" else None


@dataclass(frozen=True)
class Limits:
    """Every size the store refuses past: rows per contribution, observation key length,
    actions per domain, keys per query, and body bytes."""

    max_rows: int
    max_key_length: int
    max_body_bytes: int
    max_actions: int
    max_query_keys: int

    @classmethod
    def of(cls, settings: "Settings") -> "Limits":
        return cls(
            max_rows=settings.max_rows_per_submission,
            max_key_length=settings.max_key_length,
            max_body_bytes=settings.max_body_bytes,
            max_actions=settings.max_actions,
            max_query_keys=settings.max_query_keys,
        )
