"""The checkpoints table: a domain's counts right after every K-th version.

The counts right after version v depend only on contributions applied or retracted at or
before v, and those never change once v is committed. So a checkpoint is derived from the
ledger alone, built outside any write (`history.ensure_checkpoints`), and never trusted
without `verify` recomputing it.
"""

from collections.abc import Sequence

from sqlalchemy import Connection, Engine, insert, select
from sqlalchemy.exc import IntegrityError

from .db import write_transaction
from .deltas import Delta
from .models import checkpoints_table, domains_table


def latest(conn: Connection, domain_id: int, at_most: int) -> tuple[int, Delta] | None:
    """The newest checkpoint at or before `at_most`, with its counts."""
    row = conn.execute(
        select(checkpoints_table.c.version, checkpoints_table.c.counts)
        .where(checkpoints_table.c.domain_id == domain_id, checkpoints_table.c.version <= at_most)
        .order_by(checkpoints_table.c.version.desc())
        .limit(1)
    ).first()
    return None if row is None else (row.version, Delta.from_bytes(row.counts))


def latest_version(conn: Connection, domain_id: int, at_most: int) -> int:
    """The version of the newest checkpoint at or before `at_most`; 0 (the empty prior) if none."""
    version = conn.execute(
        select(checkpoints_table.c.version)
        .where(checkpoints_table.c.domain_id == domain_id, checkpoints_table.c.version <= at_most)
        .order_by(checkpoints_table.c.version.desc())
        .limit(1)
    ).scalar()
    return int(version) if version is not None else 0


def all_of(conn: Connection, domain_id: int) -> list[tuple[int, Delta]]:
    """Every checkpoint of a domain, oldest first (for `verify`)."""
    rows = conn.execute(
        select(checkpoints_table.c.version, checkpoints_table.c.counts)
        .where(checkpoints_table.c.domain_id == domain_id)
        .order_by(checkpoints_table.c.version)
    ).all()
    return [(row.version, Delta.from_bytes(row.counts)) for row in rows]


def store(engine: Engine, domain_id: int, created_at: object, built: Sequence[tuple[int, bytes]]) -> None:
    """Insert checkpoints of one domain, skipping any a concurrent reader stored first.

    The domain's creation time is checked under its row lock: SQLite hands a deleted
    domain's id out again, and a checkpoint must never land on its successor.
    """
    for version, counts in built:
        try:
            with write_transaction(engine) as conn:
                same = conn.execute(
                    select(domains_table.c.id)
                    .where(domains_table.c.id == domain_id, domains_table.c.created_at == created_at)
                    .with_for_update(key_share=True)
                ).first()
                if same is None:
                    return
                conn.execute(
                    insert(checkpoints_table).values(domain_id=domain_id, version=version, counts=counts)
                )
        except IntegrityError:
            continue  # stored by a concurrent reader: the same counts
