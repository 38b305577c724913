"""executable grasp records (candidates.record, trials.record) and object identity = mesh + physical properties

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-16 16:40:00

``objects.sha256`` (the canonical mesh's hash) is no longer unique: the same mesh with another mass, friction, units
or resting rule is another object. The unique key is ``uq_objects_identity`` over (sha256, mass_kg, mu_hand,
mu_table, units_in, rest). On SQLite the unique constraint can only go by a batch rebuild of ``objects``; env.py turns
foreign keys off while migrating (jobs refer to objects) and checks them afterwards.
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision = '0004'
down_revision = '0003'
branch_labels = None
depends_on = None

JSON = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")
IDENTITY = ['sha256', 'mass_kg', 'mu_hand', 'mu_table', 'units_in', 'rest']


def upgrade() -> None:
    op.add_column('candidates', sa.Column('record', JSON, nullable=True))
    op.add_column('trials', sa.Column('record', JSON, nullable=True))
    with op.batch_alter_table('objects', schema=None) as batch_op:
        batch_op.drop_constraint('uq_objects_sha256', type_='unique')
        batch_op.create_unique_constraint('uq_objects_identity', IDENTITY)
        batch_op.create_index('ix_objects_sha256', ['sha256'], unique=False)


def downgrade() -> None:
    """Back to one object per mesh: fails (IntegrityError) while two objects share a mesh — delete or merge them first."""
    with op.batch_alter_table('objects', schema=None) as batch_op:
        batch_op.drop_index('ix_objects_sha256')
        batch_op.drop_constraint('uq_objects_identity', type_='unique')
        batch_op.create_unique_constraint('uq_objects_sha256', ['sha256'])
    op.drop_column('trials', 'record')
    op.drop_column('candidates', 'record')
