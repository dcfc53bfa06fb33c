"""keys indexed on demand: a domain without a half-life records its keys once a decayed
look-up asks for them; checkpoints with narrow keys

- `domains.keys_pending`: NULL: the domain's writes do not record which contributions
  touched each key (`decay_keys`); a number N: they do, and the contributions with ids up to
  N may still lack their rows, which decayed look-ups fill in a bounded batch at a time
  (`reads.key_index`); 0: the index is complete. A domain with a half-life has always
  recorded its keys: 0.
- Checkpoints built from now on store ASCII keys one byte a character (`keys_ascii`), which
  the code of 0012 cannot read: the downgrade drops every checkpoint (derived data, built
  again from the ledger as reads ask).

Revision ID: 0013
Revises: 0012
Create Date: 2026-12-25 09:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0013"
down_revision: str | None = "0012"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("domains") as batch:
        batch.add_column(sa.Column("keys_pending", sa.BigInteger(), nullable=True))
    op.execute("UPDATE domains SET keys_pending = 0 WHERE half_life IS NOT NULL")


def downgrade() -> None:
    # The rows indexed on demand go with the column: without it, only domains with a
    # half-life may have any.
    op.execute("DELETE FROM decay_keys WHERE domain_id IN (SELECT id FROM domains WHERE half_life IS NULL)")
    with op.batch_alter_table("domains") as batch:
        batch.drop_column("keys_pending")
    op.execute("DELETE FROM checkpoints")
