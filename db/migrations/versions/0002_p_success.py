"""candidate success probability (p_success with its Wilson 95 % interval) and infeasible-trial count (issue 8)

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-16 11:30:00
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0002'
down_revision = '0001'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('candidates') as batch:
        batch.add_column(sa.Column('p_success', sa.Double(), nullable=True))
        batch.add_column(sa.Column('p_success_lo', sa.Double(), nullable=True))
        batch.add_column(sa.Column('p_success_hi', sa.Double(), nullable=True))
        batch.add_column(sa.Column('n_infeasible', sa.Integer(), server_default='0', nullable=False))


def downgrade() -> None:
    with op.batch_alter_table('candidates') as batch:
        batch.drop_column('n_infeasible')
        batch.drop_column('p_success_hi')
        batch.drop_column('p_success_lo')
        batch.drop_column('p_success')
