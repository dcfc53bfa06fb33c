"""The `priorstore` command (also `python -m priorstore`, as the client's embedded store starts it).

The store's dependencies are the `server` extra: `pip install action-priors` alone gives the SDK,
so without them the command says what to install, in one line, instead of a traceback.
"""

import sys
from importlib.util import find_spec

#: What every `priorstore` command imports; the rest of the extra comes with `serve`.
NEEDED = ("typer", "pydantic_settings", "sqlalchemy", "alembic", "fastapi", "uvicorn")


def main() -> None:
    missing = [module for module in NEEDED if find_spec(module) is None]
    if missing:
        print(
            f"error: priorstore needs the server extra: pip install 'action-priors[server]' "
            f"(missing: {', '.join(missing)})",
            file=sys.stderr,
        )
        raise SystemExit(2)
    from priorstore.ops.cli import main as run

    run()


if __name__ == "__main__":
    main()
