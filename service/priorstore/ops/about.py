"""What a running store is: the facts `serve` prints at start-up and `GET /v1/info` answers.

A newcomer's first questions are which database this is, whether its schema is current and
whether callers need a key; both places answer them from here, and neither shows a secret.
"""

from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from sqlalchemy import Engine
from sqlalchemy.engine import make_url

from ..settings import Settings
from ..store import api_keys
from ..store.migrate import current_revision


@dataclass(frozen=True)
class StoreFacts:
    version: str
    database: str | None  # an absolute SQLite path, or postgresql://user@host:port/db (never a
    # password); None to a key limited to one domain
    schema_revision: str | None
    schema_head: str | None
    auth: bool
    auth_reason: str
    workers: int
    #: The streaming replicas that answer reads (`READ_DATABASE_URL`), labelled as `database`.
    read_replicas: tuple[str, ...] = ()


def package_version() -> str:
    try:
        return version("action-priors")
    except PackageNotFoundError:  # a checkout on sys.path without an install
        return "unknown"


def database_label(database_url: str) -> str:
    """Where the counts live, without the password a URL may carry."""
    url = make_url(database_url)
    if url.get_backend_name() == "sqlite":
        return str(Path(url.database).resolve()) if url.database not in (None, "", ":memory:") else ":memory:"
    user = f"{url.username}@" if url.username else ""
    port = f":{url.port}" if url.port else ""
    return f"{url.get_backend_name()}://{user}{url.host or ''}{port}/{url.database or ''}"


def auth_state(settings: Settings, any_key: bool) -> tuple[bool, str]:
    if settings.require_auth:
        return True, "on: --require-auth (REQUIRE_AUTH)"
    if any_key:
        return True, "on: API keys have been created (it stays on when they are revoked)"
    return False, "off: no API key exists; every caller may do everything"


def describe(engine: Engine, settings: Settings, schema_head: str | None) -> StoreFacts:
    auth, reason = auth_state(settings, api_keys.any_key_created(engine))
    return StoreFacts(
        version=package_version(),
        database=database_label(settings.database_url),
        schema_revision=current_revision(engine),
        schema_head=schema_head,
        auth=auth,
        auth_reason=reason,
        workers=settings.workers,
        read_replicas=tuple(database_label(url) for url in settings.read_database_urls()),
    )


def startup_block(facts: StoreFacts, base_url: str) -> str:
    """The lines `priorstore serve` prints before uvicorn's own."""
    at_head = "head" if facts.schema_revision == facts.schema_head else f"head is {facts.schema_head}"
    lines = [
        f"priorstore {facts.version}",
        f"  url       {base_url}",
        f"  docs      {base_url}/docs",
        f"  database  {facts.database}",
        f"  schema    {facts.schema_revision} ({at_head})",
        f"  auth      {facts.auth_reason}",
        f"  workers   {facts.workers}",
    ]
    if facts.read_replicas:
        lines.append(f"  replicas  {', '.join(facts.read_replicas)}")
    return "\n".join(lines)
