"""The server extra: what the embedded store, the experiments and their command line need.

``pip install action-priors`` gives the SDK, priors, learners, envs and adapters;
``pip install 'action-priors[server]'`` adds the store (FastAPI, uvicorn, SQLAlchemy, Alembic,
psycopg, ...) and what the experiments draw with. A piece that needs it says so in one line
(`require_server`) instead of failing on the first import it cannot make.
"""

from __future__ import annotations

from importlib.util import find_spec

INSTALL = "pip install 'action-priors[server]'"
#: The import names of pyproject.toml's ``server`` extra.
SERVER_MODULES = (
    "fastapi",
    "fastapi_offline",
    "uvicorn",
    "sqlalchemy",
    "alembic",
    "psycopg",
    "pydantic",
    "pydantic_settings",
    "typer",
    "prometheus_client",
    "ijson",
    "jinja2",
    "matplotlib",
    "tqdm",
)


class MissingExtraError(ImportError):
    """A piece that needs an optional extra was used without it; the message names the extra."""


class MissingServerExtraError(MissingExtraError):
    """A piece that needs the server extra was used without it."""


def missing_server_modules() -> list[str]:
    """The server extra's modules this interpreter cannot import (none once it is installed)."""
    return [module for module in SERVER_MODULES if find_spec(module) is None]


#: The optional extras a piece checks for before it starts, by the module each installs.
EXTRA_MODULES = {"minigrid": "minigrid"}


def require_extra(extra: str, what: str) -> None:
    """Raise `MissingExtraError`, naming the extra to install, unless it is installed."""
    if find_spec(EXTRA_MODULES[extra]) is None:
        raise MissingExtraError(f"{what} needs the {extra} extra: pip install 'action-priors[{extra}]'")


def require_server(what: str) -> None:
    """Raise `MissingServerExtraError`, naming the extra to install, unless it is installed."""
    missing = missing_server_modules()
    if missing:
        names = ", ".join(missing)
        raise MissingServerExtraError(f"{what} needs the server extra: {INSTALL} (missing: {names})")
