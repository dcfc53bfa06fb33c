"""ledger indexes: the dashboard's per-write reads of a long ledger without a scan

The store page and a live view after each write ask the ledger how many contributions are
live, when it last changed and what changed between two versions. Each was a scan of the
contributions table (its rows carry the deltas): on a ledger of 1e5 contributions about
70-85 ms each, a third of a second a page. These four indexes answer them from B-trees.

Revision ID: 0012
Revises: 0011
Create Date: 2026-12-25 04:10:00
"""

from collections.abc import Sequence

from alembic import op

revision: str = "0012"
down_revision: str | None = "0011"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

INDEXES = {
    "ix_contributions_domain_version": ["domain_id", "version"],
    "ix_contributions_domain_retracted_version": ["domain_id", "retracted_version"],
    "ix_contributions_domain_created_at": ["domain_id", "created_at"],
    "ix_contributions_domain_retracted_at": ["domain_id", "retracted_at"],
}


def upgrade() -> None:
    for name, columns in INDEXES.items():
        op.create_index(name, "contributions", columns)


def downgrade() -> None:
    for name in INDEXES:
        op.drop_index(name, table_name="contributions")
