"""candidate success probability (p_success with its Wilson 95 % interval) and infeasible-trial counts (issue 8)

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-16 11:30:00

Plain ``ADD COLUMN`` / ``DROP COLUMN`` (PostgreSQL; SQLite ≥ 3.35), never a batch table rebuild: rebuilding
``jobs`` on SQLite drops the old table, and with ``PRAGMA foreign_keys=ON`` (db.session) that cascades to every
candidate of every job.
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0002'
down_revision = '0001'
branch_labels = None
depends_on = None

def _candidate_columns() -> list[sa.Column]:
    return [sa.Column('p_success', sa.Double(), nullable=True),
            sa.Column('p_success_lo', sa.Double(), nullable=True),
            sa.Column('p_success_hi', sa.Double(), nullable=True),
            sa.Column('n_infeasible', sa.Integer(), server_default='0', nullable=False)]


def upgrade() -> None:
    for column in _candidate_columns():
        op.add_column('candidates', column)
    op.add_column('jobs', sa.Column('trials_infeasible', sa.BigInteger(), server_default='0', nullable=False))


def downgrade() -> None:
    op.drop_column('jobs', 'trials_infeasible')
    for column in reversed(_candidate_columns()):
        op.drop_column('candidates', column.name)
