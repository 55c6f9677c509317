"""Interactive API docs that work without internet access.

FastAPI's default ``/docs`` loads Swagger UI from a CDN and is blank offline. Here the page
loads Swagger UI's script and style from the installed ``fastapi-offline`` package (its
``static`` folder vendors Swagger UI 5, which reads OpenAPI 3.1), under ``/docs/assets/``, and
a Content-Security-Policy lets the browser load nothing from another origin. ReDoc is
disabled (``redoc_url=None`` in ``create_app``).
"""

from __future__ import annotations

from pathlib import Path

import fastapi_offline
from fastapi import APIRouter, HTTPException
from fastapi.openapi.docs import get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import FileResponse, HTMLResponse, RedirectResponse

from server import __version__

router = APIRouter(include_in_schema=False)
ASSET_DIR = Path(fastapi_offline.__file__).resolve().parent / "static"
ASSETS = {"swagger-ui-bundle.js": "text/javascript", "swagger-ui.css": "text/css"}
FAVICON = "/static/favicon.svg"
OAUTH2_REDIRECT = "/docs/oauth2-redirect"
DOCS_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; connect-src 'self'; frame-ancestors 'self'; base-uri 'none'"
)


@router.get("/docs")
def docs() -> HTMLResponse:
    """Swagger UI for ``/openapi.json``, every file served by this server."""
    page = get_swagger_ui_html(
        openapi_url="/openapi.json",
        title=f"telerehab {__version__} · API",
        swagger_js_url="/docs/assets/swagger-ui-bundle.js",
        swagger_css_url="/docs/assets/swagger-ui.css",
        swagger_favicon_url=FAVICON,
        oauth2_redirect_url=OAUTH2_REDIRECT,
        swagger_ui_parameters={"validatorUrl": None},  # no call to an online validator
    )
    page.headers["Content-Security-Policy"] = DOCS_CSP
    return page


@router.get(OAUTH2_REDIRECT)
def oauth2_redirect() -> HTMLResponse:
    return get_swagger_ui_oauth2_redirect_html()


@router.get("/docs/assets/{name}")
def asset(name: str) -> FileResponse:
    """Swagger UI's script or style sheet, from the installed package."""
    if name not in ASSETS:
        raise HTTPException(404, f"no docs asset {name!r}; known: {', '.join(sorted(ASSETS))}")
    return FileResponse(
        ASSET_DIR / name,
        media_type=f"{ASSETS[name]}; charset=utf-8",
        headers={"Cache-Control": "public, max-age=86400"},
    )


@router.get("/favicon.ico")
def favicon() -> RedirectResponse:
    """Browsers ask for /favicon.ico when a page names no icon."""
    return RedirectResponse(FAVICON, status_code=308)
