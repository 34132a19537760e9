"""Liveness and readiness."""

from __future__ import annotations

import os
import time
from typing import Any

from fastapi import APIRouter, Depends
from fastapi.responses import JSONResponse

from app.api.deps import get_settings, get_store
from app.api.models import Health
from app.db import DatabaseUnavailable, Store
from app.settings import Settings

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health, summary="Liveness")
def healthz():
    return {"status": "ok", "checks": {}}


@router.get("/readyz", response_model=Health, summary="Readiness: database, storage, workers",
            responses={503: {"model": Health, "description": "Not ready."}})
def readyz(store: Store = Depends(get_store), settings: Settings = Depends(get_settings)):
    checks: dict[str, Any] = {}
    ok = True
    try:
        store.ping()
        checks["database"] = "ok"
        checks["workers"] = len(store.live_workers(time.time() - 3 * settings.heartbeat_timeout_s))
    except DatabaseUnavailable:  # the reason is in the server's log, not for anyone who asks
        ok, checks["database"] = False, "unavailable"
    checks["storage"] = "ok" if os.access(settings.jobs_dir, os.W_OK) else "not writable"
    ok = ok and checks["storage"] == "ok"
    body = {"status": "ok" if ok else "unavailable", "checks": checks}
    return JSONResponse(body, status_code=200 if ok else 503, headers=None if ok else {"Retry-After": "5"})
