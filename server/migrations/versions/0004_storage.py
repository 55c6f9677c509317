"""storage: episodes whose 1 kHz record the retention policy pruned

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-16

``episodes.pruned_at`` (nullable): when ``telerehab records prune`` removed the episode's
1 kHz arrays; its metrics, incidents and the checksum of what was stored stay. Added in
place (no table rebuild); downgrading (SQLite >= 3.35) drops the column.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | Sequence[str] | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column("episodes", sa.Column("pruned_at", sa.DateTime(timezone=True), nullable=True))


def downgrade() -> None:
    if op.get_bind().dialect.name == "sqlite":  # in place, never a table rebuild
        op.execute("ALTER TABLE episodes DROP COLUMN pruned_at")
    else:
        op.drop_column("episodes", "pruned_at")
