"""The FastAPI application: ``create_app(settings)`` builds it, the lifespan opens and closes its resources.

On start-up the lifespan applies the migrations (``settings.auto_migrate``), opens the database and the executor
(RQ on Redis when ``GRASPSET_REDIS_URL`` is set, else the embedded local process pool) and puts them on
``app.state`` (``db``, ``settings``, ``executor``, ``api_keys``) for the routes and the dashboard. The API process
imports ``db`` and the enqueue side of ``worker`` (``settings``, ``commands``, ``spec``) only — never the simulator
(``sim.engine``/dartpy); the pure ``sim`` modules validate uploads and job bodies.
"""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from service.api import grasp_files, grasp_sets, hands, health, jobs, objects
from service.api.problems import install_problem_handlers
from service.api.security import ApiKeys
from service.api.upload_limit import UploadLimitMiddleware
from service.api.web_security import CrossSiteRequestMiddleware, SecurityHeadersMiddleware, SessionTokens

log = logging.getLogger(__name__)
STATIC_DIR = Path(__file__).resolve().parent / "static"


def _secret_values(keys: Any) -> tuple[str, ...]:
    out = []
    for k in keys or ():
        value = k.get_secret_value() if hasattr(k, "get_secret_value") else str(k)
        if value:
            out.append(value)
    return tuple(out)


def _make_executor(settings: Any) -> Any:
    from worker.commands import make_executor

    return make_executor(settings)


def _start_reaper(settings: Any, executor: Any) -> Any:
    """In RQ mode the API runs the reaper/reconciler too (a thread; the API never forks), behind the workers' Redis
    lock, so work is recovered even when every worker died."""
    if getattr(executor, "kind", None) != "rq" or not getattr(settings, "api_reaper", False):
        return None
    from worker.reaper import Reaper

    return Reaper(settings).start()


def create_app(
    settings: Any | None = None, *, executor: Any | None = None, database: Any | None = None, dashboard: bool = True
) -> FastAPI:
    """Build the API. ``settings`` defaults to :func:`worker.settings.get_settings`; ``executor``/``database`` may be
    given (tests, the embedded CLI) and are then not closed by the app; ``dashboard=False`` leaves the HTML
    dashboard out (API-only deployments and tests)."""
    if settings is None:
        from worker.settings import get_settings

        settings = get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        own_db = database is None
        if database is None:
            from worker.runtime import get_database

            db = get_database(settings.database_url, migrate=settings.auto_migrate)
        else:
            db = database
        own_executor = executor is None
        app.state.db = db
        app.state.executor = _make_executor(settings) if own_executor else executor
        reaper = _start_reaper(settings, app.state.executor)
        from service.callbacks import CallbackDispatcher

        callbacks = CallbackDispatcher(db, settings).start()
        try:
            yield
        finally:
            callbacks.stop()
            if reaper is not None:
                reaper.stop()
            if own_executor:
                close = getattr(app.state.executor, "close", None)
                if close is not None:
                    close()
            if own_db:
                db.dispose()

    app = FastAPI(
        title="graspset",
        version=_version(),
        summary="Grasp sets from dynamic grasping simulation under object-pose uncertainty (Kim et al., T-RO 2013).",
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
    )
    app.state.settings = settings
    app.state.api_keys = ApiKeys(
        read=_secret_values(settings.api_keys_read), submit=_secret_values(settings.api_keys_submit)
    )
    install_problem_handlers(app)
    app.add_middleware(
        UploadLimitMiddleware,
        max_bytes=settings.max_upload_bytes,
        prefixes=("/v1/objects", "/v1/grasp-files", "/v1/hands"),
        max_other_bytes=getattr(settings, "max_json_bytes", None),
    )
    # Hand packages: their own (smaller or equal) limit, counted while the body streams.
    app.add_middleware(
        UploadLimitMiddleware, max_bytes=getattr(settings, "max_hand_upload_bytes", 50 << 20), prefixes=("/v1/hands",)
    )
    trusted = tuple(getattr(settings, "trusted_proxies", ()) or ())
    app.add_middleware(
        CrossSiteRequestMiddleware,
        allowed_origins=getattr(settings, "allowed_origins", ()) or (),
        trusted_proxies=trusted,
    )
    app.add_middleware(SecurityHeadersMiddleware)  # outermost: also on 403/413 answered by the ones inside
    secret = getattr(settings, "session_secret", None)
    app.state.sessions = SessionTokens(
        app.state.api_keys,
        secret=secret.get_secret_value() if secret is not None and hasattr(secret, "get_secret_value") else secret,
        ttl_s=getattr(settings, "session_ttl_s", 12 * 3600),
    )
    for module in (health, objects, grasp_files, jobs, grasp_sets, hands):
        app.include_router(module.router)
    _install_docs(app)
    if dashboard:
        _install_dashboard(app)
    return app


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("graspset")
    except PackageNotFoundError:
        return "0+unknown"


def _install_docs(app: FastAPI) -> None:
    """Swagger UI at /docs and ReDoc at /redoc from vendored assets (service/static/VERSIONS.md): no CDN."""
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    @app.get("/docs", include_in_schema=False, response_class=HTMLResponse)
    def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title="graspset API",
            oauth2_redirect_url="/docs/oauth2-redirect",
            swagger_js_url="/static/swagger-ui/swagger-ui-bundle.js",
            swagger_css_url="/static/swagger-ui/swagger-ui.css",
            swagger_favicon_url="/static/swagger-ui/favicon-32x32.png",
            swagger_ui_parameters={"validatorUrl": None},
        )

    @app.get("/docs/oauth2-redirect", include_in_schema=False, response_class=HTMLResponse)
    def swagger_redirect() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()

    @app.get("/redoc", include_in_schema=False, response_class=HTMLResponse)
    def redoc() -> HTMLResponse:
        return get_redoc_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title="graspset API",
            redoc_js_url="/static/redoc/redoc.standalone.js",
            redoc_favicon_url="/static/swagger-ui/favicon-32x32.png",
            with_google_fonts=False,
        )


def _install_dashboard(app: FastAPI) -> None:
    from service.dashboard import install

    install(app)
