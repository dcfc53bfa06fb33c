"""One line and one exit code for each way a command can fail, never a traceback.

Each exit code has one error type; every command raises these (or a library error that
`exit_for` maps onto one), and `one_line_errors` prints `error: ...` and exits with its code.
Scripts tell the failures apart by the code. This module imports nothing heavy: it is loaded
by `priorstore --help`.
"""

import functools
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import typer

EXIT_REFUSED = 1
EXIT_USAGE = 2  # as Click exits on a usage error
EXIT_NO_SUCH_FILE = 3
EXIT_TARGET_REFUSED = 4  # a directory, an existing file without --force, or the store's own
EXIT_NOT_FOUND = 5  # an unknown domain or key
EXIT_NOT_MIGRATED = 6
EXIT_DATABASE_UNAVAILABLE = 7
EXIT_PORT_UNAVAILABLE = 8  # `serve`: the address is taken (or may not be bound)

F = TypeVar("F", bound=Callable[..., Any])


class CommandFailed(Exception):
    """A failure a command reports in one line; the class names the exit code."""

    exit_code: ClassVar[int] = EXIT_REFUSED


class Refused(CommandFailed):
    """A `verify` mismatch, or a backup, restore or import that was refused."""

    exit_code = EXIT_REFUSED


class UsageError(CommandFailed):
    """A bad setting or option, or a request the command refuses as asked."""

    exit_code = EXIT_USAGE


class NoSuchFile(CommandFailed):
    exit_code = EXIT_NO_SUCH_FILE


class TargetRefused(CommandFailed):
    """A file the command will not write; the message says why."""

    exit_code = EXIT_TARGET_REFUSED


class NotFound(CommandFailed):
    exit_code = EXIT_NOT_FOUND


class NotMigrated(CommandFailed):
    exit_code = EXIT_NOT_MIGRATED


class DatabaseUnavailable(CommandFailed):
    exit_code = EXIT_DATABASE_UNAVAILABLE


class PortUnavailable(CommandFailed):
    exit_code = EXIT_PORT_UNAVAILABLE


def _missing_schema(exc: Exception) -> bool:
    text = str(getattr(exc, "orig", exc))
    return "no such table" in text or ("relation" in text and "does not exist" in text)


#: Settings whose values are never shown: a database URL may carry a password.
SECRET_SETTINGS = frozenset({"DATABASE_URL", "READ_DATABASE_URL", "METRICS_TOKEN"})


def _settings_message(exc: Any) -> str:
    """A pydantic ValidationError as `NAME=value: what is wrong`; a secret's value, or the
    whole settings a check across them was given, is never shown."""
    parts = []
    for error in exc.errors():
        name = "_".join(str(part) for part in error.get("loc", ())).upper()
        shown = "" if not name or name in SECRET_SETTINGS else f"={error.get('input')!r}"
        message = error.get("msg", "").removeprefix("Value error, ")
        parts.append(f"{name}{shown}: {message}" if name else message)
    return "bad setting: " + "; ".join(parts)


def exit_for(exc: Exception) -> tuple[int, str] | None:
    """The exit code and message of a failure, or None for a bug (which keeps its traceback).

    The library's own errors are mapped here by name of their module, so that loading this
    module loads neither SQLAlchemy nor pydantic.
    """
    if isinstance(exc, CommandFailed):
        return exc.exit_code, str(exc)
    if isinstance(exc, FileNotFoundError):
        return EXIT_NO_SUCH_FILE, f"no such file: {exc.filename or exc}"
    if isinstance(exc, IsADirectoryError | FileExistsError):
        return EXIT_TARGET_REFUSED, str(exc)
    kind = type(exc)
    if kind.__name__ == "ValidationError" and kind.__module__.startswith("pydantic"):
        return EXIT_USAGE, _settings_message(exc)
    if kind.__module__ == "priorstore.errors":  # the service's errors: one per HTTP status
        code = EXIT_NOT_FOUND if kind.__name__ == "NotFound" else EXIT_REFUSED
        return code, str(getattr(exc, "message", exc))
    if kind.__module__ == "sqlalchemy.exc" and kind.__name__ in ("OperationalError", "ProgrammingError"):
        if _missing_schema(exc):
            return EXIT_NOT_MIGRATED, "the store has no schema yet: run `priorstore migrate` first"
        if kind.__name__ == "OperationalError":
            return EXIT_DATABASE_UNAVAILABLE, f"the database is unavailable: {getattr(exc, 'orig', exc)}"
    return None


def one_line_errors(command: F) -> F:
    """Wrap a command so each known failure prints `error: ...` on stderr and exits with its code."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except Exception as exc:
            failure = exit_for(exc)
            if failure is None:
                raise
            code, message = failure
            typer.echo(f"error: {' '.join(message.split())}", err=True)  # one line, always
            raise typer.Exit(code) from None

    return wrapper  # type: ignore[return-value]
