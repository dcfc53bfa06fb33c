"""The `actionpriors` command (also `python -m actionpriors`): the experiments' command line.

It needs the server extra; without it the command says which to install, in one line.
"""

from __future__ import annotations

import sys

from actionpriors.extras import MissingServerExtraError, require_server


def main() -> None:
    try:
        require_server("the actionpriors command")
    except MissingServerExtraError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    from actionpriors.cli import main as run

    run()


if __name__ == "__main__":
    main()
