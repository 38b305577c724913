"""the planner query (grasp keys, newest-score flags, job settings hash, the planner_grasps view), grasp files for
refinement jobs, job-completion callbacks

Revision ID: 0005
Revises: 0003
Create Date: 2026-12-16 16:40:00

Plain ``ADD COLUMN`` as in 0002/0003 (a SQLite batch rebuild of ``jobs`` would cascade to candidates). Existing rows
are backfilled: ``candidates.grasp_key`` and ``jobs.settings_hash`` / ``profile`` with :mod:`db.keys`, and
``is_latest`` on the newest ``done`` row of each (object, hand, grasp_key).

The view ``planner_grasps`` reads ``candidates``, ``jobs``, ``hands`` and ``objects``: a later migration that
rebuilds one of them (SQLite batch mode) must drop the view first and create it again (``VIEW_SQL`` below).
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

import db.models
from db.keys import grasp_key, profile_of, settings_hash

revision = '0005'
down_revision = '0004'
branch_labels = None
depends_on = None

JSON = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")
LATEST_COLUMNS = ("dcu", "dbu", "p_success", "p_success_lo")

#: One row per distinct grasp (its newest score) with its provenance; ``{latest}`` is the dialect's "is_latest is
#: true" (the partial indexes' predicate, so top-N queries on the view use them).
VIEW_SQL = """
CREATE VIEW planner_grasps AS
SELECT c.id AS candidate_id, c.object_id, o.name AS object_name, c.hand_id, h.name AS hand,
       c.job_id, c."index" AS candidate_index, c.grasp_key,
       c.px, c.py, c.pz, c.qw, c.qx, c.qy, c.qz, c.pose, c.joints,
       c.sa, c.sau, c.sau_se, c.da, c.dau, c.dau_se, c.db, c.dbu, c.dbu_se, c.dc, c.dcu, c.dcu_se,
       c.p_success, c.p_success_lo, c.p_success_hi, c.trials_run, c.stopped_early, c.n_infeasible,
       c.evaluated_at, j.seed, j.settings_hash, j.profile, j.software_versions
FROM candidates c
JOIN jobs j ON j.id = c.job_id
JOIN hands h ON h.id = c.hand_id
JOIN objects o ON o.id = c.object_id
WHERE {latest}
"""


def _latest_predicate(dialect: str) -> str:
    return "c.is_latest = 1" if dialect == "sqlite" else "c.is_latest"


def upgrade() -> None:
    bind = op.get_bind()
    dialect = bind.dialect.name
    op.add_column('jobs', sa.Column('settings_hash', sa.String(length=64), nullable=True))
    op.add_column('jobs', sa.Column('profile', sa.String(length=16), nullable=True))
    op.create_index('ix_jobs_settings_hash', 'jobs', ['settings_hash'], unique=False)
    op.add_column('candidates', sa.Column('grasp_key', sa.String(length=32), nullable=True))
    op.add_column('candidates', sa.Column('is_latest', sa.Boolean(), server_default=sa.false(), nullable=False))

    # --- backfill (Python for the hashes, batched; one UPDATE for the flags)
    jobs = sa.table('jobs', sa.column('id'), sa.column('settings', JSON), sa.column('settings_hash'), sa.column('profile'))
    for job_id, stored in bind.execute(sa.select(jobs.c.id, jobs.c.settings)).all():
        stored = stored or {}
        bind.execute(
            jobs.update().where(jobs.c.id == job_id).values(settings_hash=settings_hash(stored), profile=profile_of(stored))
        )
    cands = sa.table('candidates', sa.column('id'), sa.column('pose', JSON), sa.column('joints', JSON), sa.column('grasp_key'))
    last = 0
    while True:
        rows = bind.execute(
            sa.select(cands.c.id, cands.c.pose, cands.c.joints).where(cands.c.id > last).order_by(cands.c.id).limit(5000)
        ).all()
        if not rows:
            break
        bind.execute(
            cands.update().where(cands.c.id == sa.bindparam('cid')).values(grasp_key=sa.bindparam('key')),
            [{'cid': r.id, 'key': grasp_key(r.pose, r.joints)} for r in rows],
        )
        last = rows[-1].id
    op.execute(
        "UPDATE candidates SET is_latest = true WHERE status = 'done' AND id = ("
        "SELECT c2.id FROM candidates c2 WHERE c2.object_id = candidates.object_id AND c2.hand_id = candidates.hand_id"
        " AND c2.grasp_key = candidates.grasp_key AND c2.status = 'done'"
        " ORDER BY c2.evaluated_at DESC, c2.id DESC LIMIT 1)"
    )

    op.create_index(
        'ix_candidates_grasp_key', 'candidates', ['object_id', 'hand_id', 'grasp_key', 'evaluated_at'], unique=False
    )
    for col in LATEST_COLUMNS:
        op.create_index(
            f'ix_candidates_latest_{col}',
            'candidates',
            ['object_id', 'hand_id', col, 'id'],
            unique=False,
            sqlite_where=sa.text('is_latest = 1'),
            postgresql_where=sa.text('is_latest'),
        )

    op.create_table('grasp_files',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('sha256', sa.String(length=64), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('format', sa.String(length=16), nullable=False),
    sa.Column('n_grasps', sa.Integer(), nullable=False),
    sa.Column('size_bytes', sa.Integer(), nullable=False),
    sa.Column('object_scale', sa.Double(), nullable=False),
    sa.Column('object_file', sa.Text(), nullable=True),
    sa.Column('gripper_type', sa.String(length=100), nullable=True),
    sa.Column('grasps', JSON, nullable=False),
    sa.Column('created_at', db.models.UTCDateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_grasp_files')),
    sa.UniqueConstraint('sha256', name=op.f('uq_grasp_files_sha256'))
    )
    op.create_table('job_callbacks',
    sa.Column('job_id', sa.String(length=32), nullable=False),
    sa.Column('url', sa.Text(), nullable=False),
    sa.Column('state', sa.Enum('pending', 'delivered', 'failed', name='callback_state', native_enum=False, create_constraint=True, length=16), nullable=False),
    sa.Column('attempts', sa.Integer(), nullable=False),
    sa.Column('next_attempt_at', db.models.UTCDateTime(timezone=True), nullable=False),
    sa.Column('last_status', sa.Integer(), nullable=True),
    sa.Column('last_error', sa.Text(), nullable=True),
    sa.Column('delivered_at', db.models.UTCDateTime(timezone=True), nullable=True),
    sa.Column('created_at', db.models.UTCDateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['job_id'], ['jobs.id'], name=op.f('fk_job_callbacks_job_id_jobs'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('job_id', name=op.f('pk_job_callbacks'))
    )
    op.create_index('ix_job_callbacks_due', 'job_callbacks', ['state', 'next_attempt_at'], unique=False)

    op.execute(VIEW_SQL.format(latest=_latest_predicate(dialect)))


def downgrade() -> None:
    op.execute("DROP VIEW IF EXISTS planner_grasps")
    op.drop_index('ix_job_callbacks_due', table_name='job_callbacks')
    op.drop_table('job_callbacks')
    op.drop_table('grasp_files')
    for col in LATEST_COLUMNS:
        op.drop_index(f'ix_candidates_latest_{col}', table_name='candidates')
    op.drop_index('ix_candidates_grasp_key', table_name='candidates')
    op.drop_column('candidates', 'is_latest')
    op.drop_column('candidates', 'grasp_key')
    op.drop_index('ix_jobs_settings_hash', table_name='jobs')
    op.drop_column('jobs', 'profile')
    op.drop_column('jobs', 'settings_hash')
