"""domain encoder: the name of the encoder a domain's observation keys come from

Nullable: domains created before, or by a client that does not say, record none, and
learners then cannot check the encoder.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15 01:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("domains") as batch:
        batch.add_column(sa.Column("encoder", sa.String(length=128), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("domains") as batch:
        batch.drop_column("encoder")
