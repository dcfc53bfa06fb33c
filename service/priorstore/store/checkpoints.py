"""The checkpoints table, and the only module that reads or writes it: a domain's counts right
after every K-th version.

The counts right after version v depend only on contributions applied or retracted at or
before v, and those never change once v is committed. So a checkpoint is derived from the
ledger alone, built outside any write (`history.ensure_checkpoints`), and never trusted
without `verify` recomputing it.
"""

from sqlalchemy import Connection, delete, insert, select

from .delta import Delta
from .models import checkpoints_table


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


def insert_one(conn: Connection, domain_id: int, version: int, counts: bytes) -> None:
    """Store one checkpoint (a concurrent reader may have stored the same: an IntegrityError)."""
    conn.execute(insert(checkpoints_table).values(domain_id=domain_id, version=version, counts=counts))


def forget_domain(conn: Connection, domain_id: int) -> None:
    """Delete a domain's checkpoints (`domains.remove`, under its lock)."""
    conn.execute(delete(checkpoints_table).where(checkpoints_table.c.domain_id == domain_id))
