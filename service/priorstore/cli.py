"""`priorstore`: serve the store, migrate its schema, verify its counts, and manage keys."""

import ipaddress
import os
import tempfile
from pathlib import Path
from typing import Annotated, NoReturn

import typer
import uvicorn
from sqlalchemy import Engine
from sqlalchemy.exc import DBAPIError

from . import about, cli_errors, keys, store_files, transfer
from .cli_errors import one_line_errors
from .db import make_engine, write_transaction
from .domains import renew_all_epochs
from .errors import PriorStoreError
from .migrate import current_revision, head_revision, upgrade_to_head
from .payloads import Limits
from .settings import Settings
from .slow_clients import BoundedHttpToolsProtocol
from .verify import check_all, check_domain, repair_checkpoints

app = typer.Typer(help="The action-prior store.", no_args_is_help=True, add_completion=False)
keys_app = typer.Typer(help="Create, list and revoke API keys.", no_args_is_help=True)
app.add_typer(keys_app, name="keys")

DatabaseUrl = Annotated[
    str | None,
    typer.Option(
        "--database-url",
        envvar="DATABASE_URL",
        help="SQLAlchemy URL (default: $PRIORSTORE_HOME/priorstore.sqlite, else ./data/priorstore.sqlite).",
    ),
]


def _settings(database_url: str | None, **overrides: object) -> Settings:
    values = {"database_url": database_url} if database_url else {}
    return Settings(**values, **overrides)  # type: ignore[arg-type]


def _no_sqlite_file(database_url: str) -> bool:
    """A SQLite URL whose file is missing: connecting would create it, empty."""
    path = Settings(database_url=database_url).sqlite_path()
    return path is not None and not path.is_file()


def _existing_store(database_url: str) -> Engine:
    """An engine on a store that already exists; read-only commands never create one.

    Anything else ends the command with one line naming where it looked.
    """
    where = about.database_label(database_url)
    if _no_sqlite_file(database_url):
        _fail(
            f"no store at {where} (nothing was created): pass --database-url, set PRIORSTORE_HOME, "
            "or run where `priorstore serve` ran",
            cli_errors.EXIT_NO_SUCH_FILE,
        )
    engine = make_engine(database_url)
    try:
        revision = current_revision(engine)
    except DBAPIError as exc:  # unreachable, refused, or not a database at all
        engine.dispose()
        _fail(
            f"cannot open the store at {where}: {str(exc.orig).strip().splitlines()[0]}",
            cli_errors.EXIT_DATABASE_UNAVAILABLE,
        )
    if revision is None:
        engine.dispose()
        _fail(
            f"no store at {where}: the database has no priorstore schema (run `priorstore migrate`)",
            cli_errors.EXIT_NOT_MIGRATED,
        )
    return engine


def _admin_exists(database_url: str) -> bool:
    """Whether the store has a live unscoped admin key; a missing store is only looked at."""
    if _no_sqlite_file(database_url):
        return False
    engine = make_engine(database_url)
    try:
        return current_revision(engine) is not None and keys.admin_exists(engine)
    finally:
        engine.dispose()


EXIT_USAGE = 2  # as Click exits on a usage error


def _fail(message: str, code: int) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@app.command()
def serve(
    host: Annotated[str, typer.Option(help="Address to bind.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port to bind.")] = 8000,
    workers: Annotated[int, typer.Option(min=1, help="uvicorn worker processes.")] = 1,
    database_url: DatabaseUrl = None,
    require_auth: Annotated[
        bool,
        typer.Option("--require-auth", envvar="REQUIRE_AUTH", help="Demand a key even before one exists."),
    ] = False,
    insecure: Annotated[
        bool, typer.Option("--insecure", help="Allow a non-loopback address without API keys.")
    ] = False,
    graceful_timeout: Annotated[
        float, typer.Option(min=0, help="Seconds in-flight requests get to finish after SIGTERM.")
    ] = 30.0,
) -> None:
    """Migrate the database to head, then serve the v1 API (docs at /docs)."""
    settings = _settings(database_url, require_auth=require_auth)
    upgrade_to_head(settings.database_url)
    settings = settings.model_copy(update={"workers": workers})
    engine = make_engine(settings.database_url)
    facts = about.describe(engine, settings, head_revision(settings.database_url))
    engine.dispose()
    if not (facts.auth or insecure or _is_loopback(host)):
        typer.echo(
            f"refusing to serve {host} without API keys: create one with `priorstore keys create "
            "--role admin`, pass --require-auth, or pass --insecure",
            err=True,
        )
        raise typer.Exit(2)
    os.environ["DATABASE_URL"] = settings.database_url
    os.environ["REQUIRE_AUTH"] = "true" if settings.require_auth else "false"
    os.environ["WORKERS"] = str(workers)
    typer.echo(about.startup_block(facts, f"http://{host}:{port}"), err=True)
    if workers > 1 and "PROMETHEUS_MULTIPROC_DIR" not in os.environ:
        os.environ["PROMETHEUS_MULTIPROC_DIR"] = tempfile.mkdtemp(prefix="priorstore-metrics-")
    uvicorn.run(
        "priorstore.app:create_served_app",
        factory=True,
        host=host,
        port=port,
        workers=workers,
        timeout_graceful_shutdown=int(graceful_timeout),
        log_level="info",
        access_log=False,
        proxy_headers=False,
        http=BoundedHttpToolsProtocol,  # bounds the request head: its pace and size
    )


@app.command()
def migrate(database_url: DatabaseUrl = None) -> None:
    """Bring the database schema to the newest Alembic revision."""
    upgrade_to_head(_settings(database_url).database_url)
    typer.echo("schema at head")


@app.command()
def verify(
    database_url: DatabaseUrl = None,
    repair: Annotated[
        bool, typer.Option("--repair", help="Rebuild checkpoints that differ from the ledger.")
    ] = False,
) -> None:
    """Recompute every domain's counts and checkpoints from its ledger; exit 1 on any
    mismatch left (with --repair, bad checkpoints are rebuilt and checked again)."""
    settings = _settings(database_url)
    engine = _existing_store(settings.database_url)
    failed = False
    for check in check_all(engine):
        if repair and not check.checkpoints_ok:
            repair_checkpoints(engine, check.domain, settings.checkpoint_every)
            typer.echo(f"{check.domain}: checkpoints rebuilt from the ledger")
            check = check_domain(engine, check.domain)
        status = "ok" if check.ok else "MISMATCH"
        typer.echo(f"{check.domain}: {status} ({check.n_observations} observations)")
        for problem in check.mismatches:
            typer.echo(f"  {problem}")
        failed = failed or not check.ok
    engine.dispose()
    raise typer.Exit(1 if failed else 0)


@app.command("export")
def export_command(
    domain: str,
    path: Annotated[Path, typer.Argument(help="The JSON file to write.")],
    force: Annotated[bool, typer.Option("--force", help="Replace PATH if it exists.")] = False,
    database_url: DatabaseUrl = None,
) -> None:
    """Write a domain's ledger (every contribution with its exact delta) to a file."""
    settings = _settings(database_url)
    store_files.check_target(path, settings.database_url, force=force)
    engine = _existing_store(settings.database_url)
    try:
        document = transfer.export_domain(engine, domain)
    finally:
        engine.dispose()
    store_files.write_atomically(path, document.model_dump_json().encode())
    typer.echo(f"exported {len(document.contributions)} contributions of {domain} to {path}")


@app.command("import")
def import_command(
    path: Annotated[Path, typer.Argument(help="A file written by `priorstore export`.")],
    database_url: DatabaseUrl = None,
) -> None:
    """Merge an export into this store; contributions it already has are not counted again."""
    settings = _settings(database_url)
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    try:
        result = transfer.import_file(engine, path, Limits.of(settings))
    except PriorStoreError as exc:
        typer.echo(f"import failed: {exc.message}", err=True)
        raise typer.Exit(1) from None
    finally:
        engine.dispose()
    typer.echo(
        f"{result.domain}: imported {result.imported}, already present {result.already_present}, "
        f"version {result.version}"
    )


@keys_app.command("create")
def keys_create(
    role: Annotated[str, typer.Option(help="reader, writer or admin.")],
    domain: Annotated[str | None, typer.Option(help="Limit the key to one domain.")] = None,
    label: Annotated[str, typer.Option(help="A note on who holds the key.")] = "",
    force: Annotated[
        bool, typer.Option("--force", help="Allow a non-admin key on a store with no admin key.")
    ] = False,
    database_url: DatabaseUrl = None,
) -> None:
    """Create a key and print it once; only its hash is stored.

    The first key turns auth on for every caller, so a store with no unscoped admin key only
    takes one (unless --force): a store whose only key is a reader cannot be administered.
    """
    settings = _settings(database_url)
    if not (force or (role == "admin" and domain is None) or _admin_exists(settings.database_url)):
        _fail(
            f"refusing to create a {role} key on a store with no admin key: nobody could manage keys "
            "over HTTP. Create one first with `priorstore keys create --role admin`, or pass --force",
            EXIT_USAGE,
        )
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    first = not keys.any_key_created(engine)
    key, info = keys.create(engine, role, domain, label)
    engine.dispose()
    typer.echo(key)
    typer.echo(f"prefix {info.prefix}, role {info.role}, domain {info.domain or 'any'}", err=True)
    if first:
        typer.echo(
            "auth is now ON for every caller: requests without a key get 401, and it stays on when "
            "keys are revoked. `priorstore keys create --role admin` on this machine always makes "
            "another admin key.",
            err=True,
        )


@keys_app.command("list")
def keys_list(database_url: DatabaseUrl = None) -> None:
    """List keys by prefix; the keys themselves cannot be shown."""
    engine = _existing_store(_settings(database_url).database_url)
    for info in keys.list_all(engine):
        state = f"revoked {info.revoked_at:%Y-%m-%d}" if info.revoked_at else "live"
        typer.echo(f"{info.prefix}\t{info.role}\t{info.domain or '*'}\t{state}\t{info.label}")
    engine.dispose()


@keys_app.command("revoke")
def keys_revoke(prefix: str, database_url: DatabaseUrl = None) -> None:
    """Revoke a key by its prefix; it stops working within a second."""
    engine = _existing_store(_settings(database_url).database_url)
    info = keys.revoke(engine, prefix)
    engine.dispose()
    typer.echo(f"revoked {info.prefix}")


@app.command("renew-epochs")
def renew_epochs_command(database_url: DatabaseUrl = None) -> None:
    """Give every domain a new epoch, so no ETag served before matches again: run it after
    bringing back a PostgreSQL dump (pg_restore) into a store a server uses."""
    engine = _existing_store(_settings(database_url).database_url)
    try:
        with write_transaction(engine) as conn:
            renew_all_epochs(conn)
    finally:
        engine.dispose()
    typer.echo("every domain has a new epoch: ETags served before no longer match")


@app.command("backup")
def backup_command(
    path: Annotated[Path, typer.Argument(help="The file to write the copy to.")],
    force: Annotated[bool, typer.Option("--force", help="Replace PATH if it exists.")] = False,
    database_url: DatabaseUrl = None,
) -> None:
    """Copy a live SQLite store to PATH, consistently, while it keeps serving (PostgreSQL: pg_dump)."""
    from . import backup as backups

    try:
        summary = backups.backup(_settings(database_url).database_url, path, force=force)
    except backups.BackupError as exc:
        typer.echo(f"backup failed: {exc}", err=True)
        raise typer.Exit(1) from None
    typer.echo(
        f"backed up {summary.domains} domains, {summary.contributions} contributions and "
        f"{summary.api_keys} API keys to {summary.path} ({summary.size_bytes} bytes)"
    )


@app.command("restore")
def restore_command(
    path: Annotated[Path, typer.Argument(help="A file written by `priorstore backup`.")],
    force: Annotated[bool, typer.Option("--force", help="Replace a store that holds data.")] = False,
    database_url: DatabaseUrl = None,
) -> None:
    """Bring a backup back into the configured SQLite store (PostgreSQL: pg_restore), then verify it."""
    from . import backup as backups

    settings = _settings(database_url)
    try:
        summary = backups.restore(path, settings.database_url, force=force)
    except backups.BackupError as exc:
        typer.echo(f"restore failed: {exc}", err=True)
        raise typer.Exit(1) from None
    engine = make_engine(settings.database_url)
    failed = [check.domain for check in check_all(engine) if not check.ok]
    engine.dispose()
    verdict = f"MISMATCH in {', '.join(failed)}" if failed else "ok"
    typer.echo(
        f"restored {summary.domains} domains, {summary.contributions} contributions and "
        f"{summary.api_keys} API keys into {summary.path}; verify: {verdict}"
    )
    raise typer.Exit(1 if failed else 0)


for _typer in (app, keys_app):  # every command: one line and a distinct exit code on failure
    for _command in _typer.registered_commands:
        if _command.callback is not None:
            _command.callback = one_line_errors(_command.callback)
