"""api key idempotency: a retried key creation replaces the key it made, not adds one

Nullable: keys made before, or by the CLI, carry no Idempotency-Key.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-15 04:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("api_keys") as batch:
        batch.add_column(sa.Column("idempotency_key", sa.String(length=256), nullable=True))
        batch.add_column(sa.Column("request_digest", sa.String(length=64), nullable=True))
        batch.create_unique_constraint(op.f("uq_api_keys_idempotency_key"), ["idempotency_key"])


def downgrade() -> None:
    with op.batch_alter_table("api_keys") as batch:
        batch.drop_constraint(op.f("uq_api_keys_idempotency_key"), type_="unique")
        batch.drop_column("request_digest")
        batch.drop_column("idempotency_key")
