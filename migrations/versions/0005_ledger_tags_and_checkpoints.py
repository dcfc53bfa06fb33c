"""ledger tags and checkpoints: contributions carry tags, and counts are checkpointed

- `contributions.tags`: a small string-to-string map (task id, encoder, run id...) that
  priors can be filtered by; existing contributions get an empty map.
- `checkpoints`: the counts of a domain right after every K-th version, so a prior as of a
  past version replays at most K versions of the ledger. They are derived from the ledger
  alone, so they are built on demand and `verify` recomputes every one.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-15 00:45:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("contributions", schema=None) as batch_op:
        batch_op.add_column(sa.Column("tags", sa.JSON(), server_default="{}", nullable=False))
    op.create_table(
        "checkpoints",
        sa.Column("domain_id", sa.Integer(), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("counts", sa.LargeBinary(), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["domain_id"],
            ["domains.id"],
            name=op.f("fk_checkpoints_domain_id_domains"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("domain_id", "version", name=op.f("pk_checkpoints")),
    )


def downgrade() -> None:
    op.drop_table("checkpoints")
    with op.batch_alter_table("contributions", schema=None) as batch_op:
        batch_op.drop_column("tags")
