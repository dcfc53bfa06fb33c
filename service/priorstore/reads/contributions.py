"""A domain's contributions by name: its ledger a page at a time."""

from collections.abc import Sequence

from sqlalchemy import Engine

from ..store import domains, ledger
from ..store.db import read_transaction


def list_page(
    engine: Engine,
    domain_name: str,
    after: int | None,
    limit: int,
    tags: Sequence[tuple[str, str]] = (),
) -> ledger.ContributionPage:
    """Contributions in the order they were applied, a page at a time; with `tags`, only
    those carrying every one of them."""
    with read_transaction(engine) as conn:
        record = domains.find(conn, domain_name)
        rows = ledger.page(conn, record.id, after, limit + 1, tags)
    page = [ledger.contribution(row, record.name) for row in rows[:limit]]
    return ledger.ContributionPage(contributions=page, next_after=page[-1].id if len(rows) > limit else None)
