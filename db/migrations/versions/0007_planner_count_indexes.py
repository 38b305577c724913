"""planner count: each newest-score index ix_candidates_latest_<col> also holds the other three planner scores

The planner query's total (``SELECT count(*) … WHERE object_id, hand_id, is_latest, <col> IS NOT NULL, <score> >=
…``) read one table row per match through the old ``(object_id, hand_id, <col>, id)`` indexes: 1.5 s for 10^5
matches on 10^6 rows (benchmarks/results/planner_query.json). With the other scores in the index the count, and
the thresholds of a top-N, are answered from the index alone. Same names, same partial predicate, so the top-N
plans do not change; the old shape is restored on downgrade.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-16 20:30:00
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0007'
down_revision = '0006'
branch_labels = None
depends_on = None

LATEST_COLUMNS = ("dcu", "dbu", "p_success", "p_success_lo")


def _create(col: str, extra: bool) -> None:
    others = [c for c in LATEST_COLUMNS if c != col] if extra else []
    op.create_index(
        f'ix_candidates_latest_{col}',
        'candidates',
        ['object_id', 'hand_id', col, 'id', *others],
        unique=False,
        sqlite_where=sa.text('is_latest = 1'),
        postgresql_where=sa.text('is_latest'),
    )


def upgrade() -> None:
    for col in LATEST_COLUMNS:
        op.drop_index(f'ix_candidates_latest_{col}', table_name='candidates')
        _create(col, extra=True)


def downgrade() -> None:
    for col in LATEST_COLUMNS:
        op.drop_index(f'ix_candidates_latest_{col}', table_name='candidates')
        _create(col, extra=False)
