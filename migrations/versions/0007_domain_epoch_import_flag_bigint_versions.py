"""domain epoch, import flag, 64-bit versions: one ETag names one body for the store's life

- `domains.epoch`: the identity of a domain's history, carried in every ETag and cache key;
  a restore, an import that keeps an export's versions and a checkpoint repair give it a
  new one. Existing domains get a random one each.
- `domains.importing`: set while an import that keeps versions runs (or after one was cut
  off), so reads refuse a ledger that is not complete yet.
- Versions (`domains.version`, `contributions.version` and `retracted_version`,
  `checkpoints.version`) become BIGINT: 32 bits overflow on PostgreSQL in a long-lived store.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-16 10:00:00
"""

import secrets
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

VERSION_COLUMNS = {
    "domains": ("version",),
    "contributions": ("version", "retracted_version"),
    "checkpoints": ("version",),
}
NULLABLE = {"retracted_version"}


def upgrade() -> None:
    with op.batch_alter_table("domains") as batch:
        batch.add_column(sa.Column("epoch", sa.String(length=32), nullable=True))
        batch.add_column(sa.Column("importing", sa.Boolean(), server_default=sa.false(), nullable=False))
    domains = sa.table("domains", sa.column("id", sa.Integer()), sa.column("epoch", sa.String()))
    conn = op.get_bind()
    for (domain_id,) in conn.execute(sa.select(domains.c.id)).all():
        conn.execute(domains.update().where(domains.c.id == domain_id).values(epoch=secrets.token_hex(8)))
    with op.batch_alter_table("domains") as batch:
        batch.alter_column("epoch", existing_type=sa.String(length=32), nullable=False)
    _retype(sa.Integer(), sa.BigInteger())


def downgrade() -> None:
    _retype(sa.BigInteger(), sa.Integer())
    with op.batch_alter_table("domains") as batch:
        batch.drop_column("importing")
        batch.drop_column("epoch")


def _retype(old: sa.types.TypeEngine, new: sa.types.TypeEngine) -> None:
    for table, columns in VERSION_COLUMNS.items():
        with op.batch_alter_table(table) as batch:
            for column in columns:
                batch.alter_column(column, existing_type=old, type_=new, existing_nullable=column in NULLABLE)
