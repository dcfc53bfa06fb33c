"""first answers for replays: a write replayed under its Idempotency-Key answers as it first did

- `domains.answer`: the body a domain's creation answered, when it carried a key.
- `contributions.answer`, `contributions.retraction_answer`: the bodies a submission and its
  retraction answered, when they carried a key.

Nullable: rows written without a key have nothing to replay, and a replay of a write made
before this revision answers with the row as it reads now, as it did before.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-17 09:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("domains") as batch:
        batch.add_column(sa.Column("answer", sa.LargeBinary(), nullable=True))
    with op.batch_alter_table("contributions") as batch:
        batch.add_column(sa.Column("answer", sa.LargeBinary(), nullable=True))
        batch.add_column(sa.Column("retraction_answer", sa.LargeBinary(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("contributions") as batch:
        batch.drop_column("retraction_answer")
        batch.drop_column("answer")
    with op.batch_alter_table("domains") as batch:
        batch.drop_column("answer")
