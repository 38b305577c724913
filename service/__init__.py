"""graspset.service — the composition root: FastAPI app, dashboard and the ``graspset`` CLI."""
