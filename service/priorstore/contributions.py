"""A domain's contributions by name: its ledger a page at a time, and an exact retraction."""

from collections.abc import Sequence

from sqlalchemy import Engine

from . import counts_sql, domains, ledger, metrics
from .answers import Written, contribution_answer
from .db import read_transaction, write_transaction
from .deltas import Delta
from .errors import Conflict, NotFound
from .schemas import utc_text


def retract(engine: Engine, domain_name: str, contribution_id: int, idempotency_key: str | None) -> Written:
    """Subtract exactly what a contribution added; a second retraction is a conflict, and a
    retry with the first one's Idempotency-Key returns its first answer."""
    with write_transaction(engine) as conn:
        record = domains.find(conn, domain_name)
        domains.hold(conn, record.id)
        row = ledger.locked(conn, record.id, contribution_id)
        if row is None:
            raise NotFound(
                f"no contribution {contribution_id} in domain {domain_name!r}",
                details={"contribution": contribution_id},
            )
        if row.retracted_at is not None:
            if idempotency_key is not None and idempotency_key == row.retraction_key:
                first = row.retraction_answer  # None for a retraction made before answers were kept
                return Written(first or contribution_answer(ledger.contribution(row, record.name)), True)
            raise Conflict(
                f"contribution {contribution_id} was already retracted",
                details={
                    "contribution": contribution_id,
                    "retracted_at": utc_text(row.retracted_at),
                },
            )
        counts_sql.remove_delta(conn, record.id, Delta.from_bytes(row.delta))
        version = domains.bump_version(conn, record.id)
        updated = ledger.mark_retracted(conn, contribution_id, idempotency_key, version)
        answer = contribution_answer(ledger.contribution(updated, record.name))
        if idempotency_key is not None:
            ledger.keep_retraction_answer(conn, contribution_id, answer)
    metrics.CONTRIBUTIONS_RETRACTED.inc()
    return Written(answer, replayed=False)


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
