"""graspset.db — SQLAlchemy models, sessions, planner queries and Alembic migrations (imports nothing of ours)."""
