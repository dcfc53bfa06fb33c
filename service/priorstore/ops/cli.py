"""`priorstore`: serve the store, migrate its schema, verify its counts, and manage keys.

Each command imports what it needs when it runs: `--help` and `keys list` must not pay for
uvicorn, Alembic's commands, numpy and the app (about 1 s of imports together).
"""

import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from .cli_errors import (
    EXIT_USAGE,
    DatabaseUnavailable,
    NoSuchFile,
    NotMigrated,
    Refused,
    UsageError,
    one_line_errors,
)

if TYPE_CHECKING:
    from sqlalchemy import Engine

    from ..settings import Settings

__all__ = ["EXIT_USAGE", "app", "main"]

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


def _settings(database_url: str | None, **overrides: object) -> "Settings":
    """The settings, or (through `one_line_errors`) one line naming the bad one, exit 2."""
    from ..settings import Settings

    values = {"database_url": database_url} if database_url else {}
    return Settings(**values, **overrides)  # type: ignore[arg-type]


def _no_sqlite_file(settings: "Settings") -> bool:
    """A SQLite URL whose file is missing: connecting would create it, empty."""
    path = settings.sqlite_path()
    return path is not None and not path.is_file()


def _open_store(settings: "Settings") -> tuple["Engine", str | None]:
    """An engine on an existing database and its schema revision; never creates a SQLite file.

    A missing file or an unreachable database ends the command with one line naming where it looked.
    """
    from sqlalchemy.exc import DBAPIError

    from ..store.db import make_engine
    from ..store.migrate import current_revision
    from .about import database_label

    where = database_label(settings.database_url)
    if _no_sqlite_file(settings):
        raise NoSuchFile(
            f"no store at {where} (nothing was created): pass --database-url, set PRIORSTORE_HOME, "
            "or run where `priorstore serve` ran"
        )
    engine = make_engine(settings.database_url)
    try:
        return engine, current_revision(engine)
    except DBAPIError as exc:  # unreachable, refused, or not a database at all
        engine.dispose()
        reason = str(exc.orig).strip().splitlines()[0]
        raise DatabaseUnavailable(f"cannot open the store at {where}: {reason}") from None


def _existing_store(settings: "Settings") -> "Engine":
    """An engine on a migrated store that already exists; read-only commands never create one."""
    from .about import database_label

    engine, revision = _open_store(settings)
    if revision is None:
        engine.dispose()
        raise NotMigrated(
            f"no store at {database_label(settings.database_url)}: the database has no priorstore "
            "schema (run `priorstore migrate`)"
        )
    return engine


def _keys_exist(settings: "Settings", *, admin: bool) -> bool:
    """Whether the store has a key (a live unscoped admin key, with `admin`); only looks."""
    from ..store import api_keys

    if _no_sqlite_file(settings):
        return False
    engine, revision = _open_store(settings)
    try:
        if revision is None:
            return False
        return api_keys.admin_exists(engine) if admin else api_keys.any_key_created(engine)
    finally:
        engine.dispose()


def _is_loopback(host: str) -> bool:
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@app.command()
def serve(
    host: Annotated[str, typer.Option(help="Address to bind.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535, help="Port to bind.")] = 8000,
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
    """Migrate the database to head, then serve the v1 API (docs at /docs).

    Every refusal (a bad setting, a public address without keys, a taken port) comes before
    anything is created, migrated or printed.
    """
    from .ports import check_free

    settings = _settings(database_url, require_auth=require_auth, workers=workers)
    auth_on = settings.require_auth or _keys_exist(settings, admin=False)
    if not (auth_on or insecure or _is_loopback(host)):
        raise UsageError(
            f"refusing to serve {host} without API keys: create one with `priorstore keys create "
            "--role admin`, pass --require-auth, or pass --insecure"
        )
    check_free(host, port)
    _serve(settings, host, port, graceful_timeout)


def _serve(settings: "Settings", host: str, port: int, graceful_timeout: float) -> None:
    import tempfile

    import uvicorn

    from ..store.db import make_engine
    from ..store.migrate import head_revision, upgrade_to_head
    from . import about

    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    facts = about.describe(engine, settings, head_revision(settings.database_url))
    engine.dispose()
    os.environ["DATABASE_URL"] = settings.database_url
    os.environ["REQUIRE_AUTH"] = "true" if settings.require_auth else "false"
    os.environ["WORKERS"] = str(settings.workers)
    typer.echo(about.startup_block(facts, f"http://{host}:{port}"), err=True)
    if settings.workers > 1 and "PROMETHEUS_MULTIPROC_DIR" not in os.environ:
        os.environ["PROMETHEUS_MULTIPROC_DIR"] = tempfile.mkdtemp(prefix="priorstore-metrics-")
    dashboard = None
    if settings.ui_process:  # one for all the workers, which forward /ui to it
        from .dashboard_process import Dashboard, clean_up_on_signals

        dashboard = Dashboard()
        dashboard.start()
        clean_up_on_signals(dashboard.stop)  # a server stopped by a signal stops it too
        os.environ["UI_SOCKET"] = dashboard.socket_path
    try:
        # The app and the protocol by name: uvicorn imports them in each worker, and this
        # layer never imports the HTTP one.
        uvicorn.run(
            "priorstore.app:create_served_app",
            factory=True,
            host=host,
            port=port,
            workers=settings.workers,
            timeout_graceful_shutdown=int(graceful_timeout),
            log_level=settings.log_level,
            access_log=False,
            proxy_headers=False,
            http="priorstore.api.slow_clients:BoundedHttpToolsProtocol",  # bounds the request head
        )
    finally:
        if dashboard is not None:
            dashboard.stop()


@app.command()
def migrate(database_url: DatabaseUrl = None) -> None:
    """Bring the database schema to the newest Alembic revision."""
    from ..store.migrate import upgrade_to_head

    upgrade_to_head(_settings(database_url).database_url)
    typer.echo("schema at head")


@app.command()
def verify(
    database_url: DatabaseUrl = None,
    repair: Annotated[
        bool, typer.Option("--repair", help="Rebuild checkpoints that differ from the ledger.")
    ] = False,
) -> None:
    """Recompute every domain's counts and checkpoints from its ledger; exit 1 on a mismatch.

    With --repair, bad checkpoints are rebuilt and checked again.
    """
    from .backup import counted
    from .verify import check_all, check_domain, repair_checkpoints

    settings = _settings(database_url)
    engine = _existing_store(settings)
    failed = []
    checks = check_all(engine)
    if not checks:
        typer.echo("no domains: nothing to verify")
    for check in checks:
        if repair and not check.checkpoints_ok:
            repair_checkpoints(engine, check.domain, settings.checkpoint_every)
            typer.echo(f"{check.domain}: checkpoints rebuilt from the ledger")
            check = check_domain(engine, check.domain)
        status = "ok" if check.ok else "MISMATCH"
        typer.echo(f"{check.domain}: {status} ({counted(check.n_observations, 'observation')})")
        for problem in check.mismatches:
            typer.echo(f"  {problem}")
        if not check.ok:
            failed.append(check.domain)
    engine.dispose()
    if failed:
        raise Refused(f"counts differ from the ledger in {', '.join(failed)}")


@app.command("export")
def export_command(
    domain: str,
    path: Annotated[Path, typer.Argument(help="The JSON file to write.")],
    force: Annotated[bool, typer.Option("--force", help="Replace PATH if it exists.")] = False,
    database_url: DatabaseUrl = None,
) -> None:
    """Write a domain's ledger (every contribution with its exact delta) to a file."""
    from . import store_files, transfer

    settings = _settings(database_url)
    store_files.check_target(path, settings.database_url, force=force)
    engine = _existing_store(settings)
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
    from ..settings import Limits
    from ..store.db import make_engine
    from ..store.migrate import upgrade_to_head
    from . import transfer

    settings = _settings(database_url)
    if not path.is_file():
        raise NoSuchFile(f"no such file: {path}")
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    try:
        result = transfer.import_file(engine, path, Limits.of(settings))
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
    from ..store import api_keys
    from ..store.db import make_engine
    from ..store.migrate import upgrade_to_head

    settings = _settings(database_url)
    if not (force or (role == "admin" and domain is None) or _keys_exist(settings, admin=True)):
        raise UsageError(
            f"refusing to create a {role} key on a store with no admin key: nobody could manage keys "
            "over HTTP. Create one first with `priorstore keys create --role admin`, or pass --force"
        )
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    first = not api_keys.any_key_created(engine)
    key, info = api_keys.create(engine, role, domain, label)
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
    from ..store import api_keys

    engine = _existing_store(_settings(database_url))
    try:
        found = api_keys.list_all(engine)
    finally:
        engine.dispose()
    if not found:
        typer.echo("no keys: auth is off unless --require-auth (`priorstore keys create --role admin`)")
        return
    typer.echo("prefix\trole\tdomain\tstate\tlabel")
    for info in found:
        state = f"revoked {info.revoked_at:%Y-%m-%d}" if info.revoked_at else "live"
        typer.echo(f"{info.prefix}\t{info.role}\t{info.domain or '*'}\t{state}\t{info.label}")


@keys_app.command("revoke")
def keys_revoke(prefix: str, database_url: DatabaseUrl = None) -> None:
    """Revoke a key by its prefix; it stops working within a second."""
    from ..store import api_keys

    engine = _existing_store(_settings(database_url))
    try:
        info = api_keys.revoke(engine, prefix)
    finally:
        engine.dispose()
    typer.echo(f"revoked {info.prefix}")


@app.command("renew-epochs")
def renew_epochs_command(database_url: DatabaseUrl = None) -> None:
    """Give every domain a new epoch, so no ETag served before matches again.

    Run it after bringing back a PostgreSQL dump (pg_restore) into a store a server uses.
    """
    from ..store.db import write_transaction
    from ..store.domains import renew_all_epochs

    engine = _existing_store(_settings(database_url))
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

    summary = backups.backup(_settings(database_url).database_url, path, force=force)
    typer.echo(f"backed up {summary.contents} to {summary.path} ({summary.size_bytes} bytes)")


@app.command("restore")
def restore_command(
    path: Annotated[Path, typer.Argument(help="A file written by `priorstore backup`.")],
    force: Annotated[bool, typer.Option("--force", help="Replace a store that holds data.")] = False,
    database_url: DatabaseUrl = None,
) -> None:
    """Bring a backup back into the configured SQLite store (PostgreSQL: pg_restore), then verify it."""
    from ..store.db import make_engine
    from . import backup as backups
    from .verify import check_all

    settings = _settings(database_url)
    summary = backups.restore(path, settings.database_url, force=force)
    engine = make_engine(settings.database_url)
    failed = [check.domain for check in check_all(engine) if not check.ok]
    engine.dispose()
    verdict = f"MISMATCH in {', '.join(failed)}" if failed else "ok"
    typer.echo(f"restored {summary.contents} into {summary.path}; verify: {verdict}")
    if failed:
        raise Refused(f"the restored store does not verify: counts differ in {', '.join(failed)}")


for _typer in (app, keys_app):  # every command: one line and a distinct exit code on failure
    for _command in _typer.registered_commands:
        if _command.callback is not None:
            _command.callback = one_line_errors(_command.callback)


def main() -> None:
    """The `priorstore` script: Click's usage errors are one `error:` line too, not a box."""
    try:
        code = app(standalone_mode=False)
    except typer.TyperException as exc:  # Click's exceptions, as Typer ships them
        if type(exc).__name__ == "NoArgsIsHelpError":  # `priorstore` alone: the help
            typer.echo(exc.format_message(), err=True)
            raise SystemExit(EXIT_USAGE) from None
        context = getattr(exc, "ctx", None)
        hint = f" (see `{context.command_path} --help`)" if context is not None else ""
        typer.echo(f"error: {' '.join(exc.format_message().split())}{hint}", err=True)
        raise SystemExit(exc.exit_code) from None
    except typer.Abort:
        typer.echo("error: aborted", err=True)
        raise SystemExit(1) from None
    raise SystemExit(code or 0)
