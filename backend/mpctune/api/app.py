"""The FastAPI application factory: ``/api/v1``, OpenAPI at ``/docs``, frontend at ``/``."""

from __future__ import annotations

import logging
from pathlib import Path

from fastapi import FastAPI, Response
from fastapi.responses import FileResponse
from fastapi.routing import APIRoute, iter_route_contexts
from fastapi.staticfiles import StaticFiles
from starlette.routing import compile_path
from starlette.types import ASGIApp, Receive, Scope, Send

from mpctune.api.deps import TokenCache
from mpctune.api.errors import BodySizeLimit, error_response, install_error_handlers
from mpctune.api.routers import (
    campaigns,
    identity,
    jobs,
    labelling,
    plants,
    refinements,
    results,
    rubric,
)
from mpctune.settings import Settings, get_settings
from mpctune.store import Store, open_store

API_PREFIX = "/api/v1"
_log = logging.getLogger(__name__)


def _plotly_js() -> Path:
    import plotly

    return Path(plotly.__file__).parent / "package_data" / "plotly.min.js"


def _mount_frontend(app: FastAPI, frontend_dir: Path) -> None:
    plotly_js = _plotly_js()

    @app.get("/vendor/plotly.min.js", include_in_schema=False)
    def plotly_bundle() -> FileResponse:
        return FileResponse(plotly_js, media_type="text/javascript")

    if frontend_dir.is_dir():
        app.mount("/", StaticFiles(directory=frontend_dir, html=True), name="frontend")
    else:
        _log.warning("frontend folder %s missing: serving the API only", frontend_dir)


class ApiOptions:
    """ASGI middleware: ``OPTIONS`` on an API path answers 204 with ``Allow`` (404 if no
    route has that path).

    Without it the request falls through to the frontend's static mount, which answers
    405 for any path, as if the API route refused its own methods.
    """

    def __init__(self, app: ASGIApp, api: FastAPI) -> None:
        self.app = app
        self.api = api

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = str(scope.get("path", ""))
        if (
            scope["type"] != "http"
            or scope["method"] != "OPTIONS"
            or not path.startswith(API_PREFIX + "/")
        ):
            await self.app(scope, receive, send)
            return
        allowed = _allowed_methods(self.api, path)
        if allowed:
            allow = ", ".join(sorted(allowed | {"OPTIONS"}))
            response: Response = Response(status_code=204, headers={"Allow": allow})
        else:
            response = error_response(404, f"no such API path: {path}")
        await response(scope, receive, send)


def _allowed_methods(app: FastAPI, path: str) -> set[str]:
    """The methods of the API routes whose path pattern matches ``path``."""
    allowed: set[str] = set()
    for context in iter_route_contexts(app.routes):
        route = context.original_route
        if isinstance(route, APIRoute) and "OPTIONS" not in (context.methods or ()):
            regex, _, _ = compile_path(str(context.path))
            if regex.match(path):
                allowed |= set(context.methods or ())
    return allowed


def create_app(store: Store | None = None, settings: Settings | None = None) -> FastAPI:
    """Build the service.

    Parameters
    ----------
    store : Store or None
        The store to serve; default: :func:`open_store` on ``settings.database_url``.
    settings : Settings or None
        Default: :func:`mpctune.settings.get_settings`.
    """
    settings = settings or get_settings()
    if store is None:
        store = open_store(settings.database_url)
        from mpctune.store.faults import install_from_environment

        install_from_environment(store.database.engine)  # reliability tests only
    app = FastAPI(
        title="mpctune",
        version="0.1.0",
        summary="Tune switched-LTI MPC of a diesel air path from calibrators' grades.",
        docs_url="/docs",
        openapi_url="/openapi.json",
    )
    app.state.store = store
    app.state.settings = settings
    app.state.token_cache = TokenCache()
    install_error_handlers(app)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(ApiOptions, api=app)
    routers = (identity.router, labelling.router, jobs.router, results.router, plants.router)
    for router in routers:
        app.include_router(router, prefix=API_PREFIX)

    app.include_router(rubric.router, prefix=API_PREFIX)
    app.include_router(campaigns.router, prefix=API_PREFIX)
    app.include_router(refinements.router, prefix=API_PREFIX)
    _mount_frontend(app, Path(settings.frontend_dir))
    return app
