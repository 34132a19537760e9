"""HTTP API v1 (FastAPI): meshes, jobs, progress, cancel, artifacts.

Errors are RFC 9457 ``application/problem+json``. CPU work never runs in a
request handler: uploads are parsed in a separate process (so a 100 MB mesh
neither blocks the event loop nor grows the server's memory) and jobs run in
worker processes through the queue (:mod:`app.worker`).
"""

from __future__ import annotations

import asyncio
import base64
import hashlib
import json
import multiprocessing as mp
import os
import shutil
import time
import zipfile
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import asynccontextmanager
from typing import Any, Literal

from fastapi import Depends, FastAPI, Header, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.db import TERMINAL, DatabaseUnavailable
from app.params import JobParams
from app.settings import Settings
from app.uploads import BadUpload, UploadTooLarge, receive
from app.worker import Runtime, _rfc3339, problem

PROBLEM = "application/problem+json"
API_VERSION = "1.0.0"


# ------------------------------------------------------------------ models
class ProblemModel(BaseModel):
    """RFC 9457 problem details."""

    type: str = Field(description="URI naming the kind of problem.")
    title: str
    status: int
    detail: str
    instance: str | None = None
    errors: list[dict[str, Any]] | None = Field(None, description="Field errors of a refused request body.")


class BBox(BaseModel):
    min: list[float] = Field(description="Minimum corner, input units.")
    max: list[float] = Field(description="Maximum corner, input units.")


class MeshOut(BaseModel):
    id: str
    sha256: str = Field(description="sha256 of the uploaded bytes.")
    format: str = Field(description="Format sniffed from the bytes: stl, obj, ply, off, glb, gltf, 3mf.")
    size_bytes: int
    triangles: int = Field(description="Triangles after cleaning.")
    vertices: int
    bounding_box: BBox
    bodies: int = Field(description="Connected bodies.")
    watertight: bool
    created_at: str


class ProgressOut(BaseModel):
    stage: str | None = Field(description="queued, load, facesets, segment, deform, mold, or a final status.")
    percent: float = Field(ge=0, le=100, description="Progress of the current stage.")
    message: str | None
    updated_at: str | None


class ArtifactOut(BaseModel):
    name: str
    media_type: str
    size: int
    sha256: str
    url: str


class JobOut(BaseModel):
    id: str
    status: Literal["queued", "running", "succeeded", "failed", "canceled"]
    mesh_id: str
    params: JobParams
    progress: ProgressOut
    attempts: int = Field(description="Attempts started (a worker that died counts).")
    created_at: str
    started_at: str | None
    finished_at: str | None
    error: ProblemModel | None = None
    artifacts: list[ArtifactOut] = []
    callback_url: str | None = None
    callback_status: str | None = None
    from_job: str | None = None
    links: dict[str, str]


class JobList(BaseModel):
    items: list[JobOut]
    next_cursor: str | None = Field(description="Pass as `cursor` for the next page; null on the last page.")


class JobCreate(BaseModel):
    """Body of ``POST /v1/jobs`` (JSON form)."""

    model_config = ConfigDict(extra="forbid")
    mesh_id: str = Field(min_length=1, max_length=64)
    params: JobParams = Field(default_factory=JobParams)
    callback_url: str | None = Field(
        None, max_length=2000, pattern=r"^https?://",
        description="Called with POST on completion, signed per Standard Webhooks (HMAC-SHA256).",
    )
    from_job: str | None = Field(
        None, max_length=64,
        description="A succeeded job on the same mesh: segmentation starts from its labeling (re-run with new constraints).",
    )


class Health(BaseModel):
    status: str
    checks: dict[str, Any] = {}


# ------------------------------------------------------------------ errors
class ApiError(Exception):
    def __init__(self, status: int, kind: str, title: str, detail: str, headers: dict | None = None, errors=None):
        self.status, self.kind, self.title, self.detail = status, kind, title, detail
        self.headers = headers or {}
        self.errors = errors


def problem_response(status: int, kind: str, title: str, detail: str, instance: str | None = None,
                     headers: dict | None = None, errors=None) -> JSONResponse:
    body = problem(kind, title, status, detail)
    if instance:
        body["instance"] = instance
    if errors:
        body["errors"] = errors
    return JSONResponse(body, status_code=status, media_type=PROBLEM, headers=headers)


def _errors(exc: ValidationError | RequestValidationError) -> list[dict]:
    out = []
    for e in exc.errors():
        out.append({"loc": [str(x) for x in e.get("loc", ())], "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))})
    return out


def _first_error(errors: list[dict]) -> str:
    if not errors:
        return "invalid request"
    e = errors[0]
    return f"{'.'.join(e['loc']) or 'body'}: {e['msg']}"


NOT_FOUND = {"model": ProblemModel, "description": "Not found (or owned by another key)."}
ERR = {
    401: {"model": ProblemModel, "description": "Missing or invalid API key."},
    503: {"model": ProblemModel, "description": "Job database unavailable; retry after Retry-After seconds."},
}


# -------------------------------------------------------------- conversions
def job_view(job: dict) -> dict:
    base = f"/v1/jobs/{job['id']}"
    arts = json.loads(job["artifacts"]) if job.get("artifacts") else []
    for a in arts:
        a["url"] = f"{base}/artifacts/{a['name']}"
    links = {"self": base, "cancel": f"{base}/cancel"}
    if job["status"] == "succeeded":
        links.update(report=f"{base}/report", bundle=f"{base}/bundle.zip")
    return {
        "id": job["id"],
        "status": job["status"],
        "mesh_id": job["mesh_id"],
        "params": json.loads(job["params"]),
        "progress": {
            "stage": job.get("stage"), "percent": float(job.get("percent") or 0.0),
            "message": job.get("message"), "updated_at": _rfc3339(job.get("progress_at")),
        },
        "attempts": int(job.get("attempts") or 0),
        "created_at": _rfc3339(job["created_at"]),
        "started_at": _rfc3339(job.get("started_at")),
        "finished_at": _rfc3339(job.get("finished_at")),
        "error": json.loads(job["error"]) if job.get("error") else None,
        "artifacts": arts,
        "callback_url": job.get("callback_url"),
        "callback_status": job.get("callback_status"),
        "from_job": job.get("from_job"),
        "links": links,
    }


def mesh_view(row: dict) -> dict:
    s = json.loads(row["summary"])
    return {
        "id": row["id"], "sha256": row["sha256"], "format": row["format"], "size_bytes": row["size_bytes"],
        "triangles": s["triangles"], "vertices": s["vertices"], "bounding_box": s["bounding_box"],
        "bodies": s["bodies"], "watertight": s["watertight"], "created_at": _rfc3339(row["created_at"]),
    }


def _etag(obj: Any) -> str:
    return '"' + hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:32] + '"'


def _etag_matches(header: str | None, etag: str) -> bool:
    if not header:
        return False
    return header.strip() == "*" or etag in [t.strip() for t in header.split(",")]


def parse_mesh_file(path: str, max_triangles: int) -> dict:
    """Worker-process side of an upload: load and clean, return the summary."""
    from app.meshio import load_mesh

    return load_mesh(path, max_triangles=max_triangles).summary()


# ------------------------------------------------------------------- app
def _viewer_page(viewer_dir: str) -> dict:
    """index.html and its headers: a Content-Security-Policy that allows only this
    origin's scripts plus the inline import map, by its hash."""
    import re

    with open(os.path.join(viewer_dir, "index.html"), "rb") as fh:
        html = fh.read()
    maps = re.findall(rb'<script type="importmap">(.*?)</script>', html, re.S)
    hashes = " ".join("'sha256-%s'" % base64.b64encode(hashlib.sha256(m).digest()).decode() for m in maps)
    csp = (f"default-src 'self'; script-src 'self' {hashes}; style-src 'self' 'unsafe-inline'; "
           "img-src 'self' data: blob:; connect-src 'self' blob: data:; object-src 'none'; base-uri 'none'; "
           "frame-ancestors 'none'")
    return {"html": html, "headers": {"Content-Security-Policy": csp, "X-Content-Type-Options": "nosniff",
                                      "Referrer-Policy": "no-referrer", "Cache-Control": "no-cache"}}


def create_app(settings: Settings | None = None, runtime: Runtime | None = None) -> FastAPI:
    """The FastAPI application (no workers: those run in ``heightcut worker``)."""
    settings = settings or Settings.from_env()
    rt = runtime or Runtime(settings)
    store = rt.store
    pool: dict[str, ProcessPoolExecutor | None] = {"p": None}

    def parse_pool() -> ProcessPoolExecutor:
        if pool["p"] is None:
            pool["p"] = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("forkserver"), max_tasks_per_child=50)
        return pool["p"]

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        yield
        if pool["p"] is not None:
            pool["p"].shutdown(wait=False, cancel_futures=True)
            pool["p"] = None

    app = FastAPI(
        title="heightcut",
        version=API_VERSION,
        description=(
            "Decompose a triangle mesh into height-field pieces for multi-piece molds and 3-axis milling "
            "(Herholz, Matusik, Alexa 2015). Upload a mesh, create a job, poll it, download the pieces. "
            "All errors are application/problem+json (RFC 9457)."
        ),
        license_info={"name": "GPL-3.0-or-later", "identifier": "GPL-3.0-or-later"},
        lifespan=lifespan,
    )
    app.state.runtime = rt
    app.state.settings = settings

    # ---------------------------------------------------------- handlers
    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError):
        return problem_response(exc.status, exc.kind, exc.title, exc.detail, request.url.path, exc.headers, exc.errors)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException):
        titles = {404: "Not found", 405: "Method not allowed"}
        return problem_response(exc.status_code, "http", titles.get(exc.status_code, "HTTP error"), str(exc.detail),
                                request.url.path, getattr(exc, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError):
        errs = _errors(exc)
        return problem_response(422, "validation", "Invalid request", _first_error(errs), request.url.path, errors=errs)

    @app.exception_handler(DatabaseUnavailable)
    async def _db_down(request: Request, exc: DatabaseUnavailable):
        return problem_response(503, "unavailable", "Service unavailable",
                                "the job database is not reachable; retry shortly", request.url.path, {"Retry-After": "5"})

    import sqlalchemy as sa

    @app.exception_handler(sa.exc.OperationalError)
    async def _db_op(request: Request, exc):
        return await _db_down(request, DatabaseUnavailable(str(exc)))

    @app.exception_handler(sa.exc.InterfaceError)
    async def _db_if(request: Request, exc):
        return await _db_down(request, DatabaseUnavailable(str(exc)))

    # -------------------------------------------------------------- auth
    key_cache: dict[str, tuple[str | None, float]] = {}

    async def owner(authorization: str | None = Header(None, description="`Bearer <API key>`")) -> str:
        if not settings.auth:
            return "local"
        hdr = {"WWW-Authenticate": 'Bearer realm="heightcut"'}
        if not authorization or not authorization.lower().startswith("bearer "):
            raise ApiError(401, "unauthorized", "Unauthorized", "send an API key as 'Authorization: Bearer <key>'", hdr)
        key = authorization[7:].strip()
        now = time.monotonic()
        hit = key_cache.get(key)
        if hit is not None and hit[1] > now:
            kid = hit[0]
        else:
            kid = await asyncio.to_thread(store.key_owner, key)
            if settings.auth_cache_s > 0:
                if len(key_cache) > 10_000:
                    key_cache.clear()
                key_cache[key] = (kid, now + settings.auth_cache_s)
        if kid is None:
            raise ApiError(401, "unauthorized", "Unauthorized", "the API key is unknown or revoked", hdr)
        return kid

    # ------------------------------------------------------------ viewer
    viewer_dir = os.path.join(os.path.dirname(__file__), "viewer")
    page = _viewer_page(viewer_dir)

    @app.get("/viewer/", include_in_schema=False)
    @app.get("/viewer/jobs/{job_id}", include_in_schema=False)
    def viewer_page(job_id: str | None = None):
        # The page holds no data: it asks for a key and then talks to /v1 like any client.
        return Response(page["html"], media_type="text/html; charset=utf-8", headers=page["headers"])

    @app.get("/viewer/config.json", include_in_schema=False)
    def viewer_config():
        return {"auth": settings.auth, "max_upload_bytes": settings.max_upload_bytes}

    app.mount("/viewer/static", StaticFiles(directory=viewer_dir), name="viewer-static")

    # ------------------------------------------------------------ health
    @app.get("/healthz", response_model=Health, tags=["health"], summary="Liveness")
    def healthz():
        return {"status": "ok", "checks": {}}

    @app.get("/readyz", response_model=Health, tags=["health"], summary="Readiness: database, storage, workers",
             responses={503: {"model": Health, "description": "Not ready."}})
    def readyz():
        checks: dict[str, Any] = {}
        ok = True
        try:
            store.ping()
            checks["database"] = "ok"
            checks["workers"] = len(store.live_workers(time.time() - 3 * settings.heartbeat_timeout_s))
        except DatabaseUnavailable as exc:
            ok, checks["database"] = False, f"unavailable: {exc}"
        checks["storage"] = "ok" if os.access(settings.jobs_dir, os.W_OK) else "not writable"
        ok = ok and checks["storage"] == "ok"
        body = {"status": "ok" if ok else "unavailable", "checks": checks}
        return JSONResponse(body, status_code=200 if ok else 503, headers=None if ok else {"Retry-After": "5"})

    # ------------------------------------------------------------ meshes
    upload_body = {
        "requestBody": {
            "required": True,
            "description": (
                "The mesh file, as the raw body (any Content-Type, e.g. model/stl, application/octet-stream) "
                "or as multipart/form-data with a part named `file`. The format is sniffed from the bytes. "
                "At most HEIGHTCUT_MAX_UPLOAD_BYTES (default 200 MB), checked while streaming."
            ),
            "content": {
                "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
                "multipart/form-data": {
                    "schema": {"type": "object", "required": ["file"],
                               "properties": {"file": {"type": "string", "format": "binary"}}}
                },
            },
        }
    }

    async def _receive(request: Request):
        cl = request.headers.get("content-length")
        if cl is not None and cl.isdigit() and int(cl) > settings.max_upload_bytes:
            raise ApiError(413, "too-large", "Upload too large",
                           f"the upload is {cl} bytes, more than the limit of {settings.max_upload_bytes}")
        try:
            return await receive(request.stream(), request.headers.get("content-type", ""),
                                 settings.max_upload_bytes, os.path.join(settings.meshes_dir, "_incoming"))
        except UploadTooLarge as exc:
            raise ApiError(413, "too-large", "Upload too large", str(exc)) from None
        except BadUpload as exc:
            raise ApiError(400, "bad-upload", "Malformed upload", str(exc)) from None

    async def _store_mesh(up, who: str) -> dict:
        from app.meshio import EmptyFile, MeshError, UnknownFormat

        if up.path is None:
            raise ApiError(400, "bad-upload", "Malformed upload", "the multipart body has no part named 'file'")
        try:
            if up.size == 0:
                raise ApiError(400, "empty", "Empty upload", "the upload is empty; send the mesh file as the body")
            loop = asyncio.get_running_loop()
            try:
                summary = await loop.run_in_executor(parse_pool(), parse_mesh_file, up.path, settings.max_triangles)
            except EmptyFile as exc:
                raise ApiError(400, "empty", "Empty upload", str(exc)) from None
            except UnknownFormat as exc:
                raise ApiError(415, "unsupported-format", "Unsupported mesh format", str(exc)) from None
            except MeshError as exc:
                raise ApiError(422, "invalid-mesh", "Invalid mesh", str(exc)) from None
            except BrokenProcessPool:
                pool["p"] = None
                raise ApiError(422, "invalid-mesh", "Invalid mesh",
                               "the mesh could not be parsed (the parser ran out of memory or crashed)") from None
            mesh_id = "mesh_" + up.sha256[:12] + os.urandom(4).hex()
            d = os.path.join(settings.meshes_dir, mesh_id)
            os.makedirs(d, exist_ok=True)
            path = os.path.join(d, f"original.{summary['format']}")
            os.replace(up.path, path)
            row = store.add_mesh(who, up.sha256, summary["format"], up.size, summary, path, mesh_id)
            return mesh_view(row)
        finally:
            up.discard()

    @app.post("/v1/meshes", status_code=201, response_model=MeshOut, tags=["meshes"], summary="Upload a mesh",
              openapi_extra=upload_body,
              responses={400: {"model": ProblemModel, "description": "Empty or malformed body."},
                         413: {"model": ProblemModel, "description": "Larger than the upload limit."},
                         415: {"model": ProblemModel, "description": "Not a known mesh format."},
                         422: {"model": ProblemModel, "description": "Unparsable, no triangles, non-finite, over the triangle cap."},
                         **ERR})
    async def upload_mesh(request: Request, who: str = Depends(owner)):
        up = await _receive(request)
        view = await _store_mesh(up, who)
        return JSONResponse(view, status_code=201, headers={"Location": f"/v1/meshes/{view['id']}"})

    @app.get("/v1/meshes/{mesh_id}", response_model=MeshOut, tags=["meshes"], summary="A mesh's summary",
             responses={404: NOT_FOUND, **ERR})
    def get_mesh(mesh_id: str, who: str = Depends(owner)):
        row = store.get_mesh(who, mesh_id)
        if row is None:
            raise ApiError(404, "not-found", "Not found", f"no mesh {mesh_id}")
        return mesh_view(row)

    # -------------------------------------------------------------- jobs
    def _create_job(who: str, mesh_id: str, params: JobParams, callback_url: str | None,
                    from_job: str | None = None) -> dict:
        mesh = store.get_mesh(who, mesh_id)
        if mesh is None:
            raise ApiError(404, "not-found", "Not found", f"no mesh {mesh_id}")
        triangles = json.loads(mesh["summary"])["triangles"]
        for kind in ("no_seam", "no_deform"):
            for i, r in enumerate(getattr(params, kind)):
                bad = [f for f in r.faces if f >= triangles]
                if bad:
                    errs = [{"loc": ["params", kind, str(i), "faces"], "msg": f"face index {bad[0]} >= {triangles} triangles",
                             "type": "value_error"}]
                    raise ApiError(422, "validation", "Invalid request",
                                   f"params.{kind}[{i}].faces: face index {bad[0]} is out of range [0, {triangles - 1}]",
                                   errors=errs)
        if from_job is not None:
            prev = store.get_job(who, from_job)
            if prev is None:
                raise ApiError(404, "not-found", "Not found", f"no job {from_job} (from_job)")
            if prev["status"] != "succeeded" or prev["mesh_id"] != mesh_id:
                raise ApiError(422, "bad-from-job", "Unusable from_job",
                               f"from_job must be a succeeded job on mesh {mesh_id}; {from_job} is {prev['status']} "
                               f"on mesh {prev['mesh_id']}")
        if store.count_active(who) >= settings.max_active_jobs:
            raise ApiError(429, "too-many-jobs", "Too many jobs",
                           f"this key already has {settings.max_active_jobs} queued or running jobs (the limit)",
                           {"Retry-After": "10"})
        job = store.create_job(who, mesh_id, params.model_dump(), callback_url, from_job)
        rt.enqueue(job["id"])
        return job_view(job)

    job_body = {
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/JobCreate"}},
                "multipart/form-data": {
                    "schema": {
                        "type": "object", "required": ["file"],
                        "properties": {
                            "file": {"type": "string", "format": "binary", "description": "The mesh file."},
                            "params": {"type": "string", "description": "JobParams as a JSON string."},
                            "callback_url": {"type": "string"},
                        },
                    }
                },
            },
        }
    }

    @app.post("/v1/jobs", status_code=202, response_model=JobOut, tags=["jobs"], summary="Create a job",
              description=(
                  "JSON `{mesh_id, params, callback_url}`, or multipart with the mesh as `file` and `params` as a "
                  "JSON string (upload and job in one call). An `Idempotency-Key` header replays the first "
                  "response for the same key and body; the same key with another body is refused with 422."
              ),
              openapi_extra=job_body,
              responses={400: {"model": ProblemModel, "description": "Malformed body."},
                         404: NOT_FOUND,
                         413: {"model": ProblemModel, "description": "Upload larger than the limit."},
                         415: {"model": ProblemModel, "description": "Not a known mesh format."},
                         422: {"model": ProblemModel, "description": "Invalid params or mesh, or idempotency key reused."},
                         429: {"model": ProblemModel, "description": "Too many active jobs for this key."},
                         **ERR})
    async def create_job(request: Request, who: str = Depends(owner),
                         idempotency_key: str | None = Header(None, max_length=200)):
        ctype = request.headers.get("content-type", "")
        multipart = ctype.lower().startswith("multipart/form-data")
        if multipart:
            up = await _receive(request)
            body_hash = up.body_sha256
        else:
            raw = b""
            async for chunk in request.stream():
                raw += chunk
                if len(raw) > 1 << 20:
                    raise ApiError(413, "too-large", "Body too large", "a JSON job body is at most 1 MiB")
            body_hash = hashlib.sha256(raw).hexdigest()
        if idempotency_key:
            prev = await asyncio.to_thread(store.idempotent_get, who, idempotency_key)
            if prev is not None:
                if multipart:
                    up.discard()
                if prev["body_hash"] != body_hash:
                    raise ApiError(422, "idempotency-key-reused", "Idempotency key reused",
                                   "this Idempotency-Key was used with a different request body")
                body = json.loads(prev["response"])
                return JSONResponse(body, status_code=prev["status_code"],
                                    headers={"Location": body["links"]["self"], "Retry-After": "2", "Idempotent-Replayed": "true"})
        if multipart:
            try:
                params = JobParams(**json.loads(up.fields.get("params") or "{}"))
                cb = up.fields.get("callback_url") or None
                if cb is not None and not cb.startswith(("http://", "https://")):
                    raise ApiError(422, "validation", "Invalid request", "callback_url must be an http(s) URL")
            except (ValidationError, json.JSONDecodeError, TypeError) as exc:
                up.discard()
                errs = _errors(exc) if isinstance(exc, ValidationError) else [{"loc": ["params"], "msg": str(exc), "type": "json"}]
                raise ApiError(422, "validation", "Invalid request", _first_error(errs), errors=errs) from None
            mesh = await _store_mesh(up, who)
            mesh_id, fj = mesh["id"], None
        else:
            try:
                jc = JobCreate.model_validate_json(raw or b"{}")
            except ValidationError as exc:
                errs = _errors(exc)
                raise ApiError(422, "validation", "Invalid request", _first_error(errs), errors=errs) from None
            mesh_id, params, cb, fj = jc.mesh_id, jc.params, jc.callback_url, jc.from_job
        view = await asyncio.to_thread(_create_job, who, mesh_id, params, cb, fj)
        if idempotency_key:
            if not await asyncio.to_thread(store.idempotent_put, who, idempotency_key, body_hash, 202, view):
                prev = await asyncio.to_thread(store.idempotent_get, who, idempotency_key)
                view = json.loads(prev["response"])
        return JSONResponse(view, status_code=202, headers={"Location": view["links"]["self"], "Retry-After": "2"})

    def _job(who: str, job_id: str) -> dict:
        job = store.get_job(who, job_id)
        if job is None:
            raise ApiError(404, "not-found", "Not found", f"no job {job_id}")
        return job

    @app.get("/v1/jobs/{job_id}", response_model=JobOut, tags=["jobs"], summary="A job's status, progress and artifacts",
             responses={304: {"description": "Not modified (If-None-Match)."}, 404: NOT_FOUND, **ERR})
    async def get_job(job_id: str, who: str = Depends(owner), if_none_match: str | None = Header(None)):
        view = job_view(await asyncio.to_thread(_job, who, job_id))
        tag = _etag(view)
        headers = {"ETag": tag, "Cache-Control": "no-cache"}
        if view["status"] not in TERMINAL:
            headers["Retry-After"] = "2"
        if _etag_matches(if_none_match, tag):
            return Response(status_code=304, headers=headers)
        return JSONResponse(view, headers=headers)

    @app.get("/v1/jobs", response_model=JobList, tags=["jobs"], summary="List jobs, newest first",
             responses={400: {"model": ProblemModel, "description": "Bad cursor."}, **ERR})
    def list_jobs(who: str = Depends(owner),
                  status: Literal["queued", "running", "succeeded", "failed", "canceled"] | None = Query(None),
                  limit: int = Query(20, ge=1, le=200), cursor: str | None = Query(None, max_length=500)):
        after = None
        if cursor:
            try:
                t, jid = json.loads(base64.urlsafe_b64decode(cursor.encode() + b"=" * (-len(cursor) % 4)))
                after = (float(t), str(jid))
            except Exception:
                raise ApiError(400, "bad-cursor", "Bad cursor", "the cursor is not one this API returned") from None
        rows = store.list_jobs(who, status, after, limit + 1)
        nxt = None
        if len(rows) > limit:
            rows = rows[:limit]
            last = rows[-1]
            nxt = base64.urlsafe_b64encode(json.dumps([last["created_at"], last["id"]]).encode()).decode().rstrip("=")
        return {"items": [job_view(r) for r in rows], "next_cursor": nxt}

    @app.post("/v1/jobs/{job_id}/cancel", response_model=JobOut, status_code=202, tags=["jobs"], summary="Cancel a job",
              description="A queued job is canceled at once; a running one is stopped by its worker within seconds.",
              responses={404: NOT_FOUND, 409: {"model": ProblemModel, "description": "The job already finished."}, **ERR})
    def cancel_job(job_id: str, who: str = Depends(owner)):
        job = _job(who, job_id)
        if job["status"] in TERMINAL:
            raise ApiError(409, "finished", "Job finished", f"the job is already {job['status']}")
        job = store.request_cancel(who, job_id)
        view = job_view(job)
        return JSONResponse(view, status_code=202, headers={"Location": view["links"]["self"]})

    @app.delete("/v1/jobs/{job_id}", status_code=204, tags=["jobs"], summary="Delete a job and its files",
                responses={404: NOT_FOUND, **ERR})
    def delete_job(job_id: str, who: str = Depends(owner)):
        job = store.delete_job(who, job_id)
        if job is None:
            raise ApiError(404, "not-found", "Not found", f"no job {job_id}")
        # a running job's worker finds its record gone at the next heartbeat and stops
        shutil.rmtree(os.path.join(settings.jobs_dir, job_id), ignore_errors=True)
        return Response(status_code=204)

    def _finished(who: str, job_id: str) -> tuple[dict, str]:
        job = _job(who, job_id)
        if job["status"] != "succeeded":
            raise ApiError(404, "not-ready", "No results", f"the job is {job['status']}; results exist once it succeeded")
        return job, os.path.join(settings.jobs_dir, job_id, "out")

    @app.get("/v1/jobs/{job_id}/report", tags=["jobs"], summary="report.json of a finished job",
             responses={200: {"content": {"application/json": {"schema": {"type": "object"}}}}, 404: NOT_FOUND, **ERR})
    def get_report(job_id: str, who: str = Depends(owner)):
        _, out = _finished(who, job_id)
        return FileResponse(os.path.join(out, "report.json"), media_type="application/json")

    @app.get("/v1/jobs/{job_id}/artifacts/{name:path}", tags=["jobs"], summary="Download one artifact",
             responses={200: {"content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}},
                              "description": "The file, streamed."},
                        304: {"description": "Not modified."}, 404: NOT_FOUND, **ERR})
    def get_artifact(job_id: str, name: str, who: str = Depends(owner), if_none_match: str | None = Header(None)):
        job, out = _finished(who, job_id)
        arts = {a["name"]: a for a in json.loads(job["artifacts"] or "[]")}
        a = arts.get(name)
        if a is None:
            raise ApiError(404, "not-found", "Not found", f"the job has no artifact {name!r}")
        tag = f'"{a["sha256"]}"'
        if _etag_matches(if_none_match, tag):
            return Response(status_code=304, headers={"ETag": tag})
        return FileResponse(os.path.join(out, name), media_type=a["media_type"], headers={"ETag": tag},
                            filename=os.path.basename(name))

    @app.get("/v1/jobs/{job_id}/bundle.zip", tags=["jobs"], summary="All artifacts as one zip",
             responses={200: {"content": {"application/zip": {"schema": {"type": "string", "format": "binary"}}},
                              "description": "The zip."}, 404: NOT_FOUND, **ERR})
    def get_bundle(job_id: str, who: str = Depends(owner)):
        job, out = _finished(who, job_id)
        path = os.path.join(settings.jobs_dir, job_id, "bundle.zip")
        if not os.path.exists(path):
            tmp = f"{path}.{os.getpid()}.{os.urandom(3).hex()}.tmp"
            with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
                for a in json.loads(job["artifacts"] or "[]"):
                    z.write(os.path.join(out, a["name"]), a["name"])
            os.replace(tmp, path)
        return FileResponse(path, media_type="application/zip", filename=f"{job_id}.zip")

    def custom_openapi():
        if app.openapi_schema:
            return app.openapi_schema
        from fastapi.openapi.utils import get_openapi

        doc = get_openapi(title=app.title, version=app.version, description=app.description,
                          routes=app.routes, license_info=app.license_info)
        ref = {"$ref": "#/components/schemas/ProblemModel"}
        for path_item in doc.get("paths", {}).values():
            for op in path_item.values():
                for code, resp in op.get("responses", {}).items():
                    if code.isdigit() and int(code) >= 400:
                        resp["content"] = {PROBLEM: {"schema": ref}}
                if any(p.get("in") == "header" and p.get("name") == "authorization" for p in op.get("parameters", [])):
                    op.setdefault("responses", {}).setdefault(
                        "401", {"description": "Missing or invalid API key.", "content": {PROBLEM: {"schema": ref}}})
        schemas = doc.get("components", {}).get("schemas", {})
        schemas.pop("HTTPValidationError", None)
        schemas.pop("ValidationError", None)
        app.openapi_schema = doc
        return doc

    app.openapi = custom_openapi
    return app


def write_openapi(app: FastAPI) -> str:
    """The OpenAPI document as YAML text (what ``openapi.yaml`` holds)."""
    import yaml

    return yaml.safe_dump(app.openapi(), sort_keys=False, allow_unicode=True, width=120)
