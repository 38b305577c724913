"""uploaded hands: hand_packages (URDF + hand file + meshes as a zip, by content hash) and the Robotiq 2F-85 row

Revision ID: 0006
Revises: 0003
Create Date: 2026-12-16 17:00:00
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

import db.models

revision = '0006'
down_revision = '0005'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        'hand_packages',
        sa.Column('id', sa.Integer(), nullable=False),
        sa.Column('hand_id', sa.Integer(), nullable=False),
        sa.Column('sha256', sa.String(length=64), nullable=False),
        sa.Column('archive', sa.LargeBinary(), nullable=False),
        sa.Column('n_files', sa.Integer(), nullable=False),
        sa.Column('size_bytes', sa.Integer(), nullable=False),
        sa.Column('created_at', db.models.UTCDateTime(), nullable=False),
        sa.ForeignKeyConstraint(['hand_id'], ['hands.id'], name=op.f('fk_hand_packages_hand_id_hands'),
                                ondelete='CASCADE'),
        sa.PrimaryKeyConstraint('id', name=op.f('pk_hand_packages')),
        sa.UniqueConstraint('hand_id', name=op.f('uq_hand_packages_hand_id')),
        sa.UniqueConstraint('sha256', name=op.f('uq_hand_packages_sha256')),
    )
    # The third built-in hand (sim/hands/data/robotiq_2f85).
    hands = sa.table("hands", sa.column("name", sa.String), sa.column("version", sa.String),
                     sa.column("description", sa.Text), sa.column("created_at", db.models.UTCDateTime()))
    op.bulk_insert(hands, [
        {"name": "robotiq_2f85", "version": "1", "created_at": db.models.utcnow(),
         "description": "Robotiq 2F-85 adaptive gripper (ros-industrial URDF, mimic-joint linkage)"},
    ])


def downgrade() -> None:
    op.execute(sa.text("DELETE FROM hands WHERE name = 'robotiq_2f85'"))
    op.drop_table('hand_packages')
