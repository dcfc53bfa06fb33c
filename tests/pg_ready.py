"""Is the tests' PostgreSQL reachable? `make test` asks before pytest starts (a second, not a
suite of connection errors), and conftest asks again for runs of pytest itself."""

import os
import sys

from sqlalchemy import create_engine, make_url
from sqlalchemy.exc import OperationalError
from sqlalchemy.pool import NullPool

PG_ADMIN_URL = os.environ.get("PRIORSTORE_TEST_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
#: PRIORSTORE_TEST_PG=skip runs the SQLite half only; CI runs both halves.
PG_SKIPPED = os.environ.get("PRIORSTORE_TEST_PG", "").lower() == "skip"


def unreachable() -> str | None:
    """One line saying what to do when the PostgreSQL half cannot run, else None."""
    if PG_SKIPPED:
        return None
    engine = create_engine(PG_ADMIN_URL, connect_args={"connect_timeout": 2}, poolclass=NullPool)
    try:
        with engine.connect():
            return None
    except OperationalError:
        where = make_url(PG_ADMIN_URL).render_as_string(hide_password=True)
        return (
            f"PostgreSQL is not reachable at {where}: start it (pg_ctlcluster --skip-systemctl-redirect "
            "$(ls /etc/postgresql) main start), set PRIORSTORE_TEST_PG_URL, or run the SQLite half only "
            "with PRIORSTORE_TEST_PG=skip"
        )
    finally:
        engine.dispose()


if __name__ == "__main__":
    message = unreachable()
    if message:
        print(message, file=sys.stderr)
        sys.exit(2)
