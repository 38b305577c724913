"""candidate provenance (how each candidate was sampled, and its pre-filter verdict) and the pre-filter count of jobs

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-16 12:30:00

Plain ``ADD COLUMN`` / ``DROP COLUMN`` as in 0002 (a SQLite batch rebuild of ``jobs`` would cascade to candidates).
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision = '0003'
down_revision = '0002'
branch_labels = None
depends_on = None

JSON = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")


def upgrade() -> None:
    op.add_column('candidates', sa.Column('provenance', JSON, nullable=True))
    op.add_column('jobs', sa.Column('stopped_prefilter', sa.Integer(), server_default='0', nullable=False))


def downgrade() -> None:
    op.drop_column('jobs', 'stopped_prefilter')
    op.drop_column('candidates', 'provenance')
