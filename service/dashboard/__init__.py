"""The job-status dashboard: HTML pages, live updates (SSE, polling fallback), the 3-D view, served by the API.

``install(app)`` mounts it (called from :func:`service.app.create_app`). Read-only except the cancel button, which
calls the API's ``DELETE /v1/jobs/{id}``. No CDN: three.js is vendored under ``static/vendor`` (see VENDOR.md).
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

STATIC_DIR = Path(__file__).resolve().parent / "static"
STATIC_URL = "/dashboard/static"


def install(app: FastAPI) -> None:
    """Add the dashboard routes and its static files to ``app``."""
    from .routes import DashboardAuthRequired, auth_required_handler, public_router, router

    app.include_router(public_router)
    app.include_router(router)
    app.add_exception_handler(DashboardAuthRequired, auth_required_handler)
    app.mount(STATIC_URL, StaticFiles(directory=STATIC_DIR), name="dashboard-static")
