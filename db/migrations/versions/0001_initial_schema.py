"""initial schema

Revision ID: 0001
Revises: 
Create Date: 2026-12-13 22:19:18.130744
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

import db.models

revision = '0001'
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:

    op.create_table('hands',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=100), nullable=False),
    sa.Column('version', sa.String(length=40), nullable=False),
    sa.Column('description', sa.Text(), nullable=True),
    sa.Column('joint_names', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('spec', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('created_at', db.models.UTCDateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_hands')),
    sa.UniqueConstraint('name', name=op.f('uq_hands_name'))
    )
    op.create_table('objects',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('sha256', sa.String(length=64), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('units_in', sa.String(length=8), nullable=False),
    sa.Column('mesh_format', sa.String(length=16), nullable=False),
    sa.Column('mesh_bytes', sa.LargeBinary(), nullable=False),
    sa.Column('source_sha256', sa.String(length=64), nullable=True),
    sa.Column('n_vertices', sa.Integer(), nullable=False),
    sa.Column('n_faces', sa.Integer(), nullable=False),
    sa.Column('volume_m3', sa.Double(), nullable=True),
    sa.Column('extents_m', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('mass_kg', sa.Double(), nullable=False),
    sa.Column('mu_hand', sa.Double(), nullable=False),
    sa.Column('mu_table', sa.Double(), nullable=False),
    sa.Column('com_m', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('inertia_kgm2', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('rest', sa.String(length=32), nullable=False),
    sa.Column('T_world_obj', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('is_convex', sa.Boolean(), nullable=True),
    sa.Column('info', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('created_at', db.models.UTCDateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_objects')),
    sa.UniqueConstraint('sha256', name=op.f('uq_objects_sha256'))
    )
    with op.batch_alter_table('objects', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_objects_source_sha256'), ['source_sha256'], unique=False)

    op.create_table('jobs',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('idempotency_key', sa.String(length=200), nullable=True),
    sa.Column('object_id', sa.Integer(), nullable=False),
    sa.Column('hand_id', sa.Integer(), nullable=False),
    sa.Column('settings', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('status', sa.Enum('queued', 'running', 'succeeded', 'failed', 'canceled', name='job_status', native_enum=False, create_constraint=True, length=16), nullable=False),
    sa.Column('seed', sa.BigInteger(), nullable=False),
    sa.Column('chunk_size', sa.Integer(), nullable=False),
    sa.Column('n_chunks', sa.Integer(), nullable=False),
    sa.Column('candidates_planned', sa.Integer(), nullable=False),
    sa.Column('candidates_done', sa.Integer(), nullable=False),
    sa.Column('stopped_nominal', sa.Integer(), nullable=False),
    sa.Column('stopped_stage2', sa.Integer(), nullable=False),
    sa.Column('ran_full', sa.Integer(), nullable=False),
    sa.Column('candidates_failed', sa.Integer(), nullable=False),
    sa.Column('trials_planned', sa.BigInteger(), nullable=False),
    sa.Column('trials_done', sa.BigInteger(), nullable=False),
    sa.Column('progress', sa.Double(), nullable=False),
    sa.Column('error', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('software_versions', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('executor', sa.String(length=16), nullable=True),
    sa.Column('cancel_requested', sa.Boolean(), nullable=False),
    sa.Column('created_at', db.models.UTCDateTime(timezone=True), nullable=False),
    sa.Column('started_at', db.models.UTCDateTime(timezone=True), nullable=True),
    sa.Column('finished_at', db.models.UTCDateTime(timezone=True), nullable=True),
    sa.Column('updated_at', db.models.UTCDateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['hand_id'], ['hands.id'], name=op.f('fk_jobs_hand_id_hands')),
    sa.ForeignKeyConstraint(['object_id'], ['objects.id'], name=op.f('fk_jobs_object_id_objects')),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_jobs')),
    sa.UniqueConstraint('idempotency_key', name=op.f('uq_jobs_idempotency_key'))
    )
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_jobs_created_at'), ['created_at'], unique=False)
        batch_op.create_index(batch_op.f('ix_jobs_object_id'), ['object_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_jobs_status'), ['status'], unique=False)

    op.create_table('candidates',
    sa.Column('id', sa.BigInteger().with_variant(sa.Integer(), 'sqlite'), nullable=False),
    sa.Column('job_id', sa.String(length=32), nullable=False),
    sa.Column('index', sa.Integer(), nullable=False),
    sa.Column('chunk_index', sa.Integer(), nullable=False),
    sa.Column('object_id', sa.Integer(), nullable=False),
    sa.Column('hand_id', sa.Integer(), nullable=False),
    sa.Column('status', sa.Enum('pending', 'done', 'failed', name='candidate_status', native_enum=False, create_constraint=True, length=16), nullable=False),
    sa.Column('px', sa.Double(), nullable=False),
    sa.Column('py', sa.Double(), nullable=False),
    sa.Column('pz', sa.Double(), nullable=False),
    sa.Column('qw', sa.Double(), nullable=False),
    sa.Column('qx', sa.Double(), nullable=False),
    sa.Column('qy', sa.Double(), nullable=False),
    sa.Column('qz', sa.Double(), nullable=False),
    sa.Column('pose', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('joints', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('sa', sa.Double(), nullable=True),
    sa.Column('sau', sa.Double(), nullable=True),
    sa.Column('sau_se', sa.Double(), nullable=True),
    sa.Column('da', sa.Double(), nullable=True),
    sa.Column('dau', sa.Double(), nullable=True),
    sa.Column('dau_se', sa.Double(), nullable=True),
    sa.Column('db', sa.Double(), nullable=True),
    sa.Column('dbu', sa.Double(), nullable=True),
    sa.Column('dbu_se', sa.Double(), nullable=True),
    sa.Column('dc', sa.Double(), nullable=True),
    sa.Column('dcu', sa.Double(), nullable=True),
    sa.Column('dcu_se', sa.Double(), nullable=True),
    sa.Column('trials_run', sa.Integer(), nullable=False),
    sa.Column('stopped_early', sa.String(length=16), nullable=True),
    sa.Column('n_diverged', sa.Integer(), nullable=False),
    sa.Column('failure_reason', sa.Text(), nullable=True),
    sa.Column('result', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('wall_time_s', sa.Double(), nullable=True),
    sa.Column('worker', sa.String(length=200), nullable=True),
    sa.Column('evaluated_at', db.models.UTCDateTime(timezone=True), nullable=True),
    sa.ForeignKeyConstraint(['hand_id'], ['hands.id'], name=op.f('fk_candidates_hand_id_hands')),
    sa.ForeignKeyConstraint(['job_id'], ['jobs.id'], name=op.f('fk_candidates_job_id_jobs'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['object_id'], ['objects.id'], name=op.f('fk_candidates_object_id_objects')),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_candidates')),
    sa.UniqueConstraint('job_id', 'index', name=op.f('uq_candidates_job_id_index'))
    )
    with op.batch_alter_table('candidates', schema=None) as batch_op:
        batch_op.create_index('ix_candidates_job_status', ['job_id', 'status'], unique=False)
        batch_op.create_index('ix_candidates_topn_dbu', ['object_id', 'hand_id', 'dbu'], unique=False)
        batch_op.create_index('ix_candidates_topn_dcu', ['object_id', 'hand_id', 'dcu'], unique=False)

    op.create_table('chunks',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('job_id', sa.String(length=32), nullable=False),
    sa.Column('index', sa.Integer(), nullable=False),
    sa.Column('start', sa.Integer(), nullable=False),
    sa.Column('stop', sa.Integer(), nullable=False),
    sa.Column('status', sa.Enum('queued', 'running', 'succeeded', 'failed', 'canceled', name='chunk_status', native_enum=False, create_constraint=True, length=16), nullable=False),
    sa.Column('attempts', sa.Integer(), nullable=False),
    sa.Column('worker', sa.String(length=200), nullable=True),
    sa.Column('queue_job_id', sa.String(length=100), nullable=True),
    sa.Column('error', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('started_at', db.models.UTCDateTime(timezone=True), nullable=True),
    sa.Column('finished_at', db.models.UTCDateTime(timezone=True), nullable=True),
    sa.Column('heartbeat_at', db.models.UTCDateTime(timezone=True), nullable=True),
    sa.ForeignKeyConstraint(['job_id'], ['jobs.id'], name=op.f('fk_chunks_job_id_jobs'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_chunks')),
    sa.UniqueConstraint('job_id', 'index', name=op.f('uq_chunks_job_id_index'))
    )
    op.create_table('grasp_sets',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('job_id', sa.String(length=32), nullable=False),
    sa.Column('object_id', sa.Integer(), nullable=False),
    sa.Column('hand_id', sa.Integer(), nullable=False),
    sa.Column('rule', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('n_members', sa.Integer(), nullable=False),
    sa.Column('created_at', db.models.UTCDateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['hand_id'], ['hands.id'], name=op.f('fk_grasp_sets_hand_id_hands')),
    sa.ForeignKeyConstraint(['job_id'], ['jobs.id'], name=op.f('fk_grasp_sets_job_id_jobs'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['object_id'], ['objects.id'], name=op.f('fk_grasp_sets_object_id_objects')),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_grasp_sets')),
    sa.UniqueConstraint('job_id', name=op.f('uq_grasp_sets_job_id'))
    )
    with op.batch_alter_table('grasp_sets', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_grasp_sets_object_id'), ['object_id'], unique=False)

    op.create_table('grasp_set_members',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('grasp_set_id', sa.Integer(), nullable=False),
    sa.Column('rank', sa.Integer(), nullable=False),
    sa.Column('candidate_id', sa.BigInteger().with_variant(sa.Integer(), 'sqlite'), nullable=False),
    sa.ForeignKeyConstraint(['candidate_id'], ['candidates.id'], name=op.f('fk_grasp_set_members_candidate_id_candidates'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['grasp_set_id'], ['grasp_sets.id'], name=op.f('fk_grasp_set_members_grasp_set_id_grasp_sets'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_grasp_set_members')),
    sa.UniqueConstraint('grasp_set_id', 'candidate_id', name=op.f('uq_grasp_set_members_grasp_set_id_candidate_id')),
    sa.UniqueConstraint('grasp_set_id', 'rank', name=op.f('uq_grasp_set_members_grasp_set_id_rank'))
    )
    op.create_table('trials',
    sa.Column('id', sa.BigInteger().with_variant(sa.Integer(), 'sqlite'), nullable=False),
    sa.Column('candidate_id', sa.BigInteger().with_variant(sa.Integer(), 'sqlite'), nullable=False),
    sa.Column('trial_index', sa.Integer(), nullable=False),
    sa.Column('perturbation', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('b', sa.Double(), nullable=True),
    sa.Column('c', sa.Double(), nullable=True),
    sa.Column('c_max', sa.Double(), nullable=True),
    sa.Column('a', sa.Double(), nullable=True),
    sa.Column('diverged', sa.Text(), nullable=True),
    sa.Column('infeasible', sa.Boolean(), nullable=False),
    sa.ForeignKeyConstraint(['candidate_id'], ['candidates.id'], name=op.f('fk_trials_candidate_id_candidates'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_trials')),
    sa.UniqueConstraint('candidate_id', 'trial_index', name=op.f('uq_trials_candidate_id_trial_index'))
    )

    # The built-in hands (sim.hands names); the worker fills joint names and the spec when it first uses one.
    hands = sa.table("hands", sa.column("name", sa.String), sa.column("version", sa.String),
                     sa.column("description", sa.Text), sa.column("created_at", db.models.UTCDateTime()))
    now = db.models.utcnow()
    op.bulk_insert(hands, [
        {"name": "barrett", "version": "1", "created_at": now,
         "description": "Barrett BH8-280 three-finger hand (the seed's hand)"},
        {"name": "parallel_jaw", "version": "1", "created_at": now,
         "description": "Parallel-jaw gripper, Franka Emika hand style (two prismatic fingers, 0-40 mm each)"},
    ])


def downgrade() -> None:

    op.drop_table('trials')
    op.drop_table('grasp_set_members')
    with op.batch_alter_table('grasp_sets', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_grasp_sets_object_id'))

    op.drop_table('grasp_sets')
    op.drop_table('chunks')
    with op.batch_alter_table('candidates', schema=None) as batch_op:
        batch_op.drop_index('ix_candidates_topn_dcu')
        batch_op.drop_index('ix_candidates_topn_dbu')
        batch_op.drop_index('ix_candidates_job_status')

    op.drop_table('candidates')
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_jobs_status'))
        batch_op.drop_index(batch_op.f('ix_jobs_object_id'))
        batch_op.drop_index(batch_op.f('ix_jobs_created_at'))

    op.drop_table('jobs')
    with op.batch_alter_table('objects', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_objects_source_sha256'))

    op.drop_table('objects')
    op.drop_table('hands')

