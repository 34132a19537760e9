"""Dependencies of the routes: settings, runtime, store, the caller's key, the upload parser.

Everything lives on ``app.state`` (set by :func:`app.api.create_app`), so
that a test can build several apps in one process.
"""

from __future__ import annotations

import asyncio
import time

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from app.api.problems import ApiError
from app.db import Store
from app.parsing import Parser
from app.settings import Settings
from app.worker import Runtime

#: Keys remembered by the auth cache at most (cleared when full).
KEY_CACHE_SIZE = 10_000


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_runtime(request: Request) -> Runtime:
    return request.app.state.runtime


def get_store(request: Request) -> Store:
    return request.app.state.runtime.store


def get_parser(request: Request) -> Parser:
    return request.app.state.parser


#: The API key scheme (an "Authorize" button in /docs); errors are ours, as problem+json.
BEARER = HTTPBearer(auto_error=False, scheme_name="apiKey", bearerFormat="hck_...",
                    description="An API key from `heightcut keys create`, sent as `Authorization: Bearer hck_...`.")


async def owner(request: Request, credentials: HTTPAuthorizationCredentials | None = Depends(BEARER)) -> str:
    """The id of the caller's API key ("local" without auth); 401 otherwise."""
    settings: Settings = request.app.state.settings
    if not settings.auth:
        return "local"
    hdr = {"WWW-Authenticate": 'Bearer realm="heightcut"'}
    if credentials is None or credentials.scheme.lower() != "bearer" or not credentials.credentials.strip():
        raise ApiError(401, "unauthorized", "Unauthorized", "send an API key as 'Authorization: Bearer <key>'", hdr)
    key = credentials.credentials.strip()
    cache: dict[str, tuple[str | None, float]] = request.app.state.key_cache
    now = time.monotonic()
    hit = cache.get(key)
    if hit is not None and hit[1] > now:
        kid = hit[0]
    else:
        kid = await asyncio.to_thread(request.app.state.runtime.store.key_owner, key)
        if settings.auth_cache_s > 0:
            if len(cache) > KEY_CACHE_SIZE:
                cache.clear()
            cache[key] = (kid, now + settings.auth_cache_s)
    if kid is None:
        raise ApiError(401, "unauthorized", "Unauthorized", "the API key is unknown or revoked", hdr)
    return kid
