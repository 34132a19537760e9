"""The browser viewer: a static page that talks to /v1 like any client."""

from __future__ import annotations

import base64
import hashlib
import os
import re
from functools import lru_cache

from fastapi import APIRouter, Depends, FastAPI
from fastapi.responses import Response
from fastapi.staticfiles import StaticFiles

from app.api.deps import get_settings
from app.settings import Settings

VIEWER_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(__file__))), "viewer")

router = APIRouter(include_in_schema=False)


@lru_cache(maxsize=1)
def _viewer_page(viewer_dir: str) -> dict:
    """index.html and its headers: a Content-Security-Policy that allows only this
    origin's scripts plus the inline import map, by its hash."""
    with open(os.path.join(viewer_dir, "index.html"), "rb") as fh:
        html = fh.read()
    maps = re.findall(rb'<script type="importmap">(.*?)</script>', html, re.S)
    hashes = " ".join(f"'sha256-{base64.b64encode(hashlib.sha256(m).digest()).decode()}'" for m in maps)
    csp = (f"default-src 'self'; script-src 'self' {hashes}; style-src 'self' 'unsafe-inline'; "
           "img-src 'self' data: blob:; connect-src 'self' blob: data:; object-src 'none'; base-uri 'none'; "
           "frame-ancestors 'none'")
    return {"html": html, "headers": {"Content-Security-Policy": csp, "X-Content-Type-Options": "nosniff",
                                      "Referrer-Policy": "no-referrer", "Cache-Control": "no-cache"}}


def viewer_csp() -> str:
    """The viewer page's Content-Security-Policy."""
    return str(_viewer_page(VIEWER_DIR)["headers"]["Content-Security-Policy"])


@router.get("/viewer/")
@router.get("/viewer/jobs/{job_id}")
def viewer_page(job_id: str | None = None):
    # The page holds no data: it asks for a key and then talks to /v1 like any client.
    page = _viewer_page(VIEWER_DIR)
    return Response(page["html"], media_type="text/html; charset=utf-8", headers=page["headers"])


@router.get("/viewer/config.json")
def viewer_config(settings: Settings = Depends(get_settings)):
    return {"auth": settings.auth, "max_upload_bytes": settings.max_upload_bytes}


@router.get("/docs")
def swagger_ui():
    """Swagger UI for openapi.json, its script and style from the package (no CDN)."""
    from fastapi.openapi.docs import get_swagger_ui_html

    base = "/viewer/static/vendor/swagger-ui"
    return get_swagger_ui_html(openapi_url="/openapi.json", title="heightcut API",
                               swagger_js_url=f"{base}/swagger-ui-bundle.js", swagger_css_url=f"{base}/swagger-ui.css",
                               swagger_favicon_url=f"{base}/favicon-32x32.png")


def mount_static(app: FastAPI) -> None:
    """The viewer's scripts and styles under /viewer/static."""
    app.mount("/viewer/static", StaticFiles(directory=VIEWER_DIR), name="viewer-static")
