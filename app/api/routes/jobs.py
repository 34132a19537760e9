"""Jobs: create (JSON or multipart with the mesh), poll, list, cancel, delete."""

from __future__ import annotations

import asyncio
import base64
import hashlib
import json
import os
import shutil
from typing import Literal

from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi.responses import JSONResponse, Response
from pydantic import ValidationError
from starlette.requests import ClientDisconnect

from app.api import crud
from app.api.deps import Parser, get_parser, get_runtime, get_settings, get_store, owner
from app.api.models import JobCreate, JobForm, JobList, JobOut, ProblemModel
from app.api.problems import ERR, NOT_FOUND, ApiError, field_errors, first_error
from app.db import TERMINAL, Store
from app.settings import Settings
from app.views import job_view
from app.worker import Runtime
from pipeline.params import JobParams

router = APIRouter(tags=["jobs"])

#: Largest JSON job body.
MAX_JSON_BODY = 1 << 20

JOB_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/JobCreate"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["file"],
                    "additionalProperties": False,
                    "properties": {
                        "file": {"type": "string", "format": "binary", "description": "The mesh file."},
                        "params": {"type": "string", "description": "JobParams as a JSON string (JobForm)."},
                        "callback_url": {"type": "string", "format": "uri", "maxLength": 2000},
                    },
                }
            },
        },
    }
}


def _etag(obj) -> str:
    return '"' + hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:32] + '"'


def etag_matches(header: str | None, etag: str) -> bool:
    """An If-None-Match header matches ``etag``."""
    if not header:
        return False
    return header.strip() == "*" or etag in [t.strip() for t in header.split(",")]


async def _json_body(request: Request) -> bytes:
    raw = b""
    try:
        async for chunk in request.stream():
            raw += chunk
            if len(raw) > MAX_JSON_BODY:
                raise ApiError(413, "too-large", "Body too large", "a JSON job body is at most 1 MiB")
    except ClientDisconnect:
        raise ApiError(400, "client-disconnected", "Client disconnected", "the body was cut off") from None
    return raw


def _multipart_fields(up, settings: Settings) -> tuple[JobParams, str | None]:
    """Params and callback of a multipart job; 422 (and the upload discarded) when invalid."""
    try:
        form = JobForm(params=json.loads(up.fields.get("params") or "{}"),
                       callback_url=up.fields.get("callback_url") or None)
        if form.callback_url is not None:
            crud.check_callback(form.callback_url, settings)
        return form.params, form.callback_url
    except (ValidationError, json.JSONDecodeError, TypeError) as exc:
        up.discard()
        errs = (
            field_errors(exc)
            if isinstance(exc, ValidationError)
            else [{"loc": ["params"], "msg": str(exc), "type": "json"}]
        )
        raise ApiError(422, "validation", "Invalid request", first_error(errs), errors=errs) from None
    except ApiError:
        up.discard()
        raise


def _replay(prev: dict, body_hash: str) -> JSONResponse:
    """The first response of an idempotent request; 422 for another body under the same key."""
    if prev["body_hash"] != body_hash:
        raise ApiError(
            422,
            "idempotency-key-reused",
            "Idempotency key reused",
            "this Idempotency-Key was used with a different request body",
        )
    body = json.loads(prev["response"])
    return JSONResponse(
        body,
        status_code=prev["status_code"],
        headers={"Location": body["links"]["self"], "Retry-After": "2", "Idempotent-Replayed": "true"},
    )


@router.post(
    "/v1/jobs",
    status_code=202,
    response_model=JobOut,
    summary="Create a job",
    description=(
        "JSON `{mesh_id, params, callback_url}`, or multipart with the mesh as `file` and `params` as a "
        "JSON string (upload and job in one call). An `Idempotency-Key` header replays the first "
        "response for the same key and body; the same key with another body is refused with 422."
    ),
    openapi_extra=JOB_BODY,
    responses={
        400: {"model": ProblemModel, "description": "Malformed body."},
        404: NOT_FOUND,
        413: {"model": ProblemModel, "description": "Upload larger than the limit."},
        415: {"model": ProblemModel, "description": "Not a known mesh format."},
        422: {"model": ProblemModel, "description": "Invalid params or mesh, or idempotency key reused."},
        429: {"model": ProblemModel, "description": "Too many active jobs for this key."},
        **ERR,
    },
)
async def create_job(
    request: Request,
    who: str = Depends(owner),
    idempotency_key: str | None = Header(None, max_length=200),
    rt: Runtime = Depends(get_runtime),
    settings: Settings = Depends(get_settings),
    parser: Parser = Depends(get_parser),
):
    store = rt.store
    multipart = request.headers.get("content-type", "").lower().startswith("multipart/form-data")
    if multipart:
        up = await crud.receive_upload(request, settings)
        body_hash = up.body_sha256
    else:
        raw = await _json_body(request)
        body_hash = hashlib.sha256(raw).hexdigest()
    if idempotency_key:
        prev = await asyncio.to_thread(store.idempotent_get, who, idempotency_key)
        if prev is not None:
            if multipart:
                up.discard()
            return _replay(prev, body_hash)
    if multipart:
        params, cb = _multipart_fields(up, settings)
        mesh, _ = await crud.store_mesh(up, who, store, settings, parser)
        mesh_id, fj = mesh["id"], None
    else:
        try:
            jc = JobCreate.model_validate_json(raw or b"{}")
        except ValidationError as exc:
            errs = field_errors(exc)
            raise ApiError(422, "validation", "Invalid request", first_error(errs), errors=errs) from None
        mesh_id, params, cb, fj = jc.mesh_id, jc.params, jc.callback_url, jc.from_job
    idem = (idempotency_key, body_hash) if idempotency_key else None
    made = await asyncio.to_thread(crud.create_job, rt, who, mesh_id, params, cb, fj, idem, multipart)
    if not made.created:  # a concurrent request with the same key won: answer as it did
        assert made.replay is not None
        return _replay(made.replay, body_hash)
    view = job_view(made.job)
    return JSONResponse(view, status_code=202, headers={"Location": view["links"]["self"], "Retry-After": "2"})


@router.get(
    "/v1/jobs/{job_id}",
    response_model=JobOut,
    summary="A job's status, progress and artifacts",
    responses={304: {"description": "Not modified (If-None-Match)."}, 404: NOT_FOUND, **ERR},
)
async def get_job(
    job_id: str, who: str = Depends(owner), if_none_match: str | None = Header(None), store: Store = Depends(get_store)
):
    view = job_view(await asyncio.to_thread(crud.job_or_404, store, who, job_id))
    tag = _etag(view)
    headers = {"ETag": tag, "Cache-Control": "no-cache"}
    if view["status"] not in TERMINAL:
        headers["Retry-After"] = "2"
    if etag_matches(if_none_match, tag):
        return Response(status_code=304, headers=headers)
    return JSONResponse(view, headers=headers)


def _decode_cursor(cursor: str) -> tuple[float, str]:
    try:
        t, jid = json.loads(base64.urlsafe_b64decode(cursor.encode() + b"=" * (-len(cursor) % 4)))
        return float(t), str(jid)
    except Exception:
        raise ApiError(400, "bad-cursor", "Bad cursor", "the cursor is not one this API returned") from None


@router.get(
    "/v1/jobs",
    response_model=JobList,
    summary="List jobs, newest first",
    responses={400: {"model": ProblemModel, "description": "Bad cursor."}, **ERR},
)
def list_jobs(
    who: str = Depends(owner),
    status: Literal["queued", "running", "succeeded", "failed", "canceled"] | None = Query(None),
    limit: int = Query(20, ge=1, le=200),
    cursor: str | None = Query(None, max_length=500),
    store: Store = Depends(get_store),
):
    after = _decode_cursor(cursor) if cursor else None
    rows = store.list_jobs(who, status, after, limit + 1)
    nxt = None
    if len(rows) > limit:
        rows = rows[:limit]
        last = rows[-1]
        nxt = base64.urlsafe_b64encode(json.dumps([last["created_at"], last["id"]]).encode()).decode().rstrip("=")
    return {"items": [job_view(r) for r in rows], "next_cursor": nxt}


@router.post(
    "/v1/jobs/{job_id}/cancel",
    response_model=JobOut,
    status_code=202,
    summary="Cancel a job",
    description="A queued job is canceled at once; a running one is stopped by its worker within seconds.",
    responses={404: NOT_FOUND, 409: {"model": ProblemModel, "description": "The job already finished."}, **ERR},
)
def cancel_job(job_id: str, who: str = Depends(owner), store: Store = Depends(get_store)):
    job = crud.job_or_404(store, who, job_id)
    if job["status"] in TERMINAL:
        raise ApiError(409, "finished", "Job finished", f"the job is already {job['status']}")
    canceled = store.request_cancel(who, job_id)
    if canceled is None:  # deleted meanwhile
        raise ApiError(404, "not-found", "Not found", f"no job {job_id}")
    view = job_view(canceled)
    return JSONResponse(view, status_code=202, headers={"Location": view["links"]["self"]})


@router.delete(
    "/v1/jobs/{job_id}", status_code=204, summary="Delete a job and its files", responses={404: NOT_FOUND, **ERR}
)
def delete_job(
    job_id: str,
    who: str = Depends(owner),
    store: Store = Depends(get_store),
    settings: Settings = Depends(get_settings),
):
    job = store.delete_job(who, job_id)
    if job is None:
        raise ApiError(404, "not-found", "Not found", f"no job {job_id}")
    # a running job's worker finds its record gone at the next heartbeat and stops
    shutil.rmtree(os.path.join(settings.jobs_dir, job_id), ignore_errors=True)
    return Response(status_code=204)
