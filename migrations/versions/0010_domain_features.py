"""domain features: the feature layout of a domain's structured observation keys

- `domains.features`: the layout its encoder declares (`{separator, features: [{name,
  values}]}`), so the store can rank the features (`GET /v1/domains/{name}/features`) and
  priors can back off over them.

Nullable: domains without one, those made before this revision among them, have opaque
keys, and their feature reads are refused.

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-16 20:30:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010"
down_revision: str | None = "0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("domains") as batch:
        batch.add_column(sa.Column("features", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("domains") as batch:
        batch.drop_column("features")
