"""domain half-life: a domain's counts may decay by version

- `domains.half_life`: the half-life, in versions, its prior reads decay the ledger's
  contributions by (docs/design.md, "The math"), unless a read asks for another.

Nullable: domains without one, those made before this revision among them, do not decay,
and their reads answer as they did before.

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-16 18:30:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009"
down_revision: str | None = "0008"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("domains") as batch:
        batch.add_column(sa.Column("half_life", sa.Float(precision=53), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("domains") as batch:
        batch.drop_column("half_life")
