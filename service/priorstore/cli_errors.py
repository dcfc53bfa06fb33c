"""One line and a distinct exit code for each way a command can fail, never a traceback.

Scripts tell the failures apart by the code; 1 stays what it was (a `verify` mismatch, a
refused backup, restore or import) and 2 is a usage error, as Click makes it.
"""

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import typer
from sqlalchemy.exc import OperationalError, ProgrammingError

from .errors import NotFound
from .store_files import TargetRefused

EXIT_NO_SUCH_FILE = 3
EXIT_TARGET_REFUSED = 4  # a directory, an existing file without --force, or the store's own
EXIT_NOT_FOUND = 5  # an unknown domain or key
EXIT_NOT_MIGRATED = 6
EXIT_DATABASE_UNAVAILABLE = 7

F = TypeVar("F", bound=Callable[..., Any])


def _missing_schema(exc: Exception) -> bool:
    text = str(getattr(exc, "orig", exc))
    return "no such table" in text or ("relation" in text and "does not exist" in text)


def _failure(exc: Exception) -> tuple[int, str] | None:
    if isinstance(exc, FileNotFoundError):
        return EXIT_NO_SUCH_FILE, f"no such file: {exc.filename or exc}"
    if isinstance(exc, IsADirectoryError | FileExistsError | TargetRefused):
        return EXIT_TARGET_REFUSED, str(exc)
    if isinstance(exc, NotFound):
        return EXIT_NOT_FOUND, exc.message
    if isinstance(exc, OperationalError | ProgrammingError):
        if _missing_schema(exc):
            return EXIT_NOT_MIGRATED, "the store has no schema yet: run `priorstore migrate` first"
        if isinstance(exc, OperationalError):
            return EXIT_DATABASE_UNAVAILABLE, f"the database is unavailable: {exc.orig}"
    return None


def one_line_errors(command: F) -> F:
    """Wrap a command so each known failure prints `error: ...` on stderr and exits with its code."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except Exception as exc:
            failure = _failure(exc)
            if failure is None:
                raise
            code, message = failure
            typer.echo(f"error: {' '.join(message.split())}", err=True)  # one line, always
            raise typer.Exit(code) from None

    return wrapper  # type: ignore[return-value]
