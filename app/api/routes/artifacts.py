"""A finished job's report, artifacts and bundle."""

from __future__ import annotations

import json
import os
import zipfile

from fastapi import APIRouter, Depends, Header
from fastapi.responses import FileResponse, Response

from app.api import crud
from app.api.deps import get_settings, get_store, owner
from app.api.models import Report
from app.api.problems import ERR, NOT_FOUND, ApiError
from app.api.routes.jobs import etag_matches
from app.db import Store
from app.settings import Settings

router = APIRouter(tags=["jobs"])


@router.get(
    "/v1/jobs/{job_id}/report",
    summary="report.json of a finished job",
    responses={200: {"model": Report, "description": "report.json (see Report)."}, 404: NOT_FOUND, **ERR},
)
def get_report(
    job_id: str,
    who: str = Depends(owner),
    store: Store = Depends(get_store),
    settings: Settings = Depends(get_settings),
):
    _, out = crud.finished_job(store, settings, who, job_id)
    return FileResponse(os.path.join(out, "report.json"), media_type="application/json")


@router.get(
    "/v1/jobs/{job_id}/artifacts/{name:path}",
    summary="Download one artifact",
    response_class=FileResponse,
    responses={
        200: {
            "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}},
            "description": "The file, streamed.",
        },
        304: {"description": "Not modified."},
        404: NOT_FOUND,
        **ERR,
    },
)
def get_artifact(
    job_id: str,
    name: str,
    who: str = Depends(owner),
    if_none_match: str | None = Header(None),
    store: Store = Depends(get_store),
    settings: Settings = Depends(get_settings),
):
    job, out = crud.finished_job(store, settings, who, job_id)
    arts = {a["name"]: a for a in json.loads(job["artifacts"] or "[]")}
    a = arts.get(name)
    if a is None:
        raise ApiError(404, "not-found", "Not found", f"the job has no artifact {name!r}")
    tag = f'"{a["sha256"]}"'
    if etag_matches(if_none_match, tag):
        return Response(status_code=304, headers={"ETag": tag})
    return FileResponse(
        os.path.join(out, name), media_type=a["media_type"], headers={"ETag": tag}, filename=os.path.basename(name)
    )


@router.get(
    "/v1/jobs/{job_id}/bundle.zip",
    summary="All artifacts as one zip",
    response_class=FileResponse,
    responses={
        200: {
            "content": {"application/zip": {"schema": {"type": "string", "format": "binary"}}},
            "description": "The zip.",
        },
        404: NOT_FOUND,
        **ERR,
    },
)
def get_bundle(
    job_id: str,
    who: str = Depends(owner),
    store: Store = Depends(get_store),
    settings: Settings = Depends(get_settings),
):
    job, out = crud.finished_job(store, settings, who, job_id)
    path = os.path.join(settings.jobs_dir, job_id, "bundle.zip")
    if not os.path.exists(path):
        tmp = f"{path}.{os.getpid()}.{os.urandom(3).hex()}.tmp"
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            for a in json.loads(job["artifacts"] or "[]"):
                z.write(os.path.join(out, a["name"]), a["name"])
        os.replace(tmp, path)
    return FileResponse(path, media_type="application/zip", filename=f"{job_id}.zip")
