"""forward decay: a domain with a half-life keeps its decayed counts at write time

- `counts.decayed`: for a domain with a half-life H, the sum over the live contributions
  of each cell of delta * 2^((v - B)/H), v the version that applied it, so a live read
  decays with one multiplication (`counting.forward_decay`); NULL for other domains.
- `counts.decayed_slack`: a bound on the rounding error of `decayed`.
- `domains.decay_base`: B, that base version; NULL for a domain without a half-life.
- `decay_keys`: for a domain with a half-life, which contributions touched each key, so a
  decayed read of a few keys that replays the ledger decodes only their deltas.

Existing domains with a half-life get B = their version, their decayed counts summed from
their ledger here, in id order, and their keys (the deltas are read as the store keeps
them: npz).

Revision ID: 0011
Revises: 0010
Create Date: 2026-12-16 20:30:00
"""

from collections import defaultdict
from collections.abc import Sequence

import numpy as np
import sqlalchemy as sa
from alembic import op

from priorstore.store.delta import Delta

revision: str = "0011"
down_revision: str | None = "0010"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

UNIT = 2.0**-53


def upgrade() -> None:
    op.add_column("counts", sa.Column("decayed", sa.Float(precision=53), nullable=True))
    op.add_column("counts", sa.Column("decayed_slack", sa.Float(precision=53), nullable=True))
    with op.batch_alter_table("domains") as batch:
        batch.add_column(sa.Column("decay_base", sa.BigInteger(), nullable=True))
    op.create_table(
        "decay_keys",
        sa.Column("domain_id", sa.Integer(), nullable=False),
        sa.Column("obs_key", sa.String(length=512), nullable=False),
        sa.Column("contribution_id", sa.Integer(), nullable=False),
        sa.PrimaryKeyConstraint("domain_id", "obs_key", "contribution_id", name=op.f("pk_decay_keys")),
        sqlite_with_rowid=False,
    )
    conn = op.get_bind()
    decaying = conn.execute(
        sa.text("SELECT id, version, half_life FROM domains WHERE half_life IS NOT NULL")
    ).all()
    for domain_id, version, half_life in decaying:
        _backfill(conn, int(domain_id), int(version), float(half_life))


def _backfill(conn: sa.Connection, domain_id: int, base: int, half_life: float) -> None:
    """Every cell's decayed count from the live ledger, with B = the domain's version, and
    every contribution's keys."""
    sums: dict[tuple[str, int], float] = defaultdict(float)
    terms: dict[tuple[str, int], int] = defaultdict(int)
    rows = conn.execute(
        sa.text(
            "SELECT id, version, retracted_version, delta FROM contributions WHERE domain_id = :d ORDER BY id"
        ),
        {"d": domain_id},
    )
    for contribution_id, version, retracted_version, blob in rows:
        delta = Delta.from_bytes(blob)
        conn.execute(
            sa.text("INSERT INTO decay_keys (domain_id, obs_key, contribution_id) VALUES (:d, :k, :c)"),
            [{"d": domain_id, "k": key, "c": contribution_id} for key in delta.keys.tolist()],
        )
        if retracted_version is not None:
            continue
        scaled = delta.count * np.exp2((int(version) - base) / half_life)
        for key, action, amount in zip(
            delta.row_keys().tolist(), delta.action.tolist(), scaled.tolist(), strict=True
        ):
            sums[key, action] += amount
            terms[key, action] += 1
    conn.execute(
        sa.text("UPDATE counts SET decayed = 0, decayed_slack = 0 WHERE domain_id = :d"), {"d": domain_id}
    )
    if sums:
        conn.execute(
            sa.text(
                "UPDATE counts SET decayed = :x, decayed_slack = :s "
                "WHERE domain_id = :d AND obs_key = :k AND action = :a"
            ),
            [
                {"x": x, "s": UNIT * terms[cell] * abs(x), "d": domain_id, "k": cell[0], "a": cell[1]}
                for cell, x in sums.items()
            ],
        )
    conn.execute(sa.text("UPDATE domains SET decay_base = :b WHERE id = :d"), {"b": base, "d": domain_id})


def downgrade() -> None:
    op.drop_table("decay_keys")
    with op.batch_alter_table("domains") as batch:
        batch.drop_column("decay_base")
    op.drop_column("counts", "decayed_slack")
    op.drop_column("counts", "decayed")
