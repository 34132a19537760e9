"""Reads and writes of mesh and job records on behalf of a route (blocking: call
them in a thread from async routes)."""

from __future__ import annotations

import asyncio
import json
import math
import os

from starlette.requests import ClientDisconnect

from app.api.problems import ApiError
from app.callbacks import CallbackRefused, CallbackUnresolvable, allow_list, check_url
from app.db import Creation, Store, TooManyActive
from app.parsing import ParseFailed, Parser
from app.settings import Settings
from app.uploads import BadUpload, UploadTooLarge, receive
from app.views import job_view, mesh_view
from app.worker import Runtime
from pipeline.memory import MemoryBudgetExceeded, check_budget, estimate_before_facesets
from pipeline.params import JobParams
from pipeline.run import runs_removal_rounds
from segment.expansion.driver import restart_processes


async def receive_upload(request, settings: Settings):
    """Stream the request body to a temporary file under the size cap.

    Raises
    ------
    ApiError
        413 over the cap (by Content-Length or while streaming), 400 malformed.
    """
    cl = request.headers.get("content-length")
    if cl is not None and cl.isdigit() and int(cl) > settings.max_upload_bytes:
        raise ApiError(
            413,
            "too-large",
            "Upload too large",
            f"the upload is {cl} bytes, more than the limit of {settings.max_upload_bytes}",
        )
    try:
        return await receive(
            request.stream(),
            request.headers.get("content-type", ""),
            settings.max_upload_bytes,
            os.path.join(settings.meshes_dir, "_incoming"),
        )
    except UploadTooLarge as exc:
        raise ApiError(413, "too-large", "Upload too large", str(exc)) from None
    except ClientDisconnect:  # nobody reads the answer; no traceback in the log
        raise ApiError(400, "client-disconnected", "Client disconnected", "the upload was cut off") from None
    except BadUpload as exc:
        raise ApiError(400, "bad-upload", "Malformed upload", str(exc)) from None


async def store_mesh(up, who: str, store: Store, settings: Settings, parser: Parser) -> tuple[dict, bool]:
    """Parse a received upload in its own process (:mod:`app.parsing`) and store it.

    The same bytes uploaded again by the same key give the mesh stored first.

    Returns
    -------
    view : dict
        The mesh's view.
    created : bool
        False when the mesh was stored before.

    Raises
    ------
    ApiError
        400 empty, 413 over the key's storage quota, 415 unknown format, 422 an invalid mesh.
    """
    from pipeline.meshio import EmptyFile, MeshError, UnknownFormat

    if up.path is None:
        raise ApiError(400, "bad-upload", "Malformed upload", "the multipart body has no part named 'file'")
    try:
        if up.size == 0:
            raise ApiError(400, "empty", "Empty upload", "the upload is empty; send the mesh file as the body")
        same = await asyncio.to_thread(store.find_mesh, who, up.sha256)
        if same is not None and os.path.exists(same["path"]):
            return mesh_view(same), False
        used = await asyncio.to_thread(store.mesh_bytes, who)
        if used + up.size > settings.max_mesh_bytes:
            raise ApiError(413, "quota", "Storage quota exceeded",
                           f"this key stores {used} bytes of meshes; {up.size} more would pass its quota of "
                           f"{settings.max_mesh_bytes} bytes: delete meshes (DELETE /v1/meshes/{{id}})")
        try:
            summary = await parser.parse(up.path, settings.max_triangles)
        except EmptyFile as exc:
            raise ApiError(400, "empty", "Empty upload", str(exc)) from None
        except UnknownFormat as exc:
            raise ApiError(415, "unsupported-format", "Unsupported mesh format", str(exc)) from None
        except MeshError as exc:
            raise ApiError(422, "invalid-mesh", "Invalid mesh", str(exc)) from None
        except ParseFailed as exc:
            raise ApiError(422, "invalid-mesh", "Invalid mesh", f"the mesh could not be parsed: {exc}") from None
        mesh_id = "mesh_" + up.sha256[:12] + os.urandom(4).hex()
        d = os.path.join(settings.meshes_dir, mesh_id)
        os.makedirs(d, exist_ok=True)
        path = os.path.join(d, f"original.{summary['format']}")
        os.replace(up.path, path)
        row = await asyncio.to_thread(store.add_mesh, who, up.sha256, summary["format"], up.size, summary, path,
                                      mesh_id)
        return mesh_view(row), True
    finally:
        up.discard()


def _check_regions(params: JobParams, triangles: int) -> None:
    """422 when a constraint region names a face the mesh does not have."""
    for kind in ("no_seam", "no_deform"):
        for i, r in enumerate(getattr(params, kind)):
            bad = [f for f in r.faces if f >= triangles]
            if bad:
                errs = [
                    {
                        "loc": ["params", kind, str(i), "faces"],
                        "msg": f"face index {bad[0]} >= {triangles} triangles",
                        "type": "value_error",
                    }
                ]
                raise ApiError(
                    422,
                    "validation",
                    "Invalid request",
                    f"params.{kind}[{i}].faces: face index {bad[0]} is out of range [0, {triangles - 1}]",
                    errors=errs,
                )


def _check_lengths(params: JobParams, bbox: dict) -> None:
    """422 when a length parameter is out of range for the mesh (before anything is stored)."""
    diag = math.dist(bbox["min"], bbox["max"])
    try:
        params.check_lengths(diag)
    except ValueError as exc:
        name = str(exc).split(" ", 1)[0].split("[")[0]
        errs = [{"loc": ["params", name], "msg": str(exc), "type": "value_error"}]
        raise ApiError(422, "validation", "Invalid request", f"params.{exc}", errors=errs) from None


def check_callback(url: str, settings: Settings) -> None:
    """422 for a callback URL the service may not call (an unresolvable host is
    accepted: it may resolve by the time the job ends, and is checked again then)."""
    try:
        check_url(url, allow_list(settings.callback_allow))
    except CallbackUnresolvable:
        return
    except CallbackRefused as exc:
        errs = [{"loc": ["callback_url"], "msg": str(exc), "type": "value_error"}]
        raise ApiError(422, "validation", "Invalid request", f"callback_url: {exc}", errors=errs) from None


def create_job(
    rt: Runtime,
    who: str,
    mesh_id: str,
    params: JobParams,
    callback_url: str | None,
    from_job: str | None = None,
    idempotency: tuple[str, str] | None = None,
    callback_checked: bool = False,
) -> Creation:
    """Check a new job against its mesh, earlier job and the operator's limits; record
    it atomically with the key's quota and idempotency key (:meth:`Store.create_job`),
    and enqueue it. ``callback_checked``: the caller checked ``callback_url`` already
    (a multipart job, before its mesh was stored)."""
    store, settings = rt.store, rt.settings
    mesh = store.get_mesh(who, mesh_id)
    if mesh is None:
        raise ApiError(404, "not-found", "Not found", f"no mesh {mesh_id}")
    summary = json.loads(mesh["summary"])
    _check_regions(params, summary["triangles"])
    _check_lengths(params, summary["bounding_box"])
    _check_limits(params, settings)
    _check_memory(params, summary["triangles"], settings)
    if from_job is not None:
        prev = store.get_job(who, from_job)
        if prev is None:
            raise ApiError(404, "not-found", "Not found", f"no job {from_job} (from_job)")
        if prev["status"] != "succeeded" or prev["mesh_id"] != mesh_id:
            raise ApiError(
                422,
                "bad-from-job",
                "Unusable from_job",
                f"from_job must be a succeeded job on mesh {mesh_id}; {from_job} is {prev['status']} "
                f"on mesh {prev['mesh_id']}",
            )
    if callback_url is not None and not callback_checked:
        check_callback(callback_url, settings)
    try:
        made = store.create_job(who, mesh_id, params.model_dump(), callback_url, from_job,
                                max_active=settings.max_active_jobs, idempotency=idempotency, render=job_view)
    except TooManyActive as exc:
        raise ApiError(429, "too-many-jobs", "Too many jobs", str(exc), {"Retry-After": "10"}) from None
    if made.created:
        rt.enqueue(made.job["id"])
    return made


def _check_limits(params: JobParams, settings: Settings) -> None:
    """422 when a parameter exceeds a limit the operator set for this service."""
    for name, value, limit in (("direction_budget", params.direction_budget, settings.max_directions),
                               ("restarts", params.restarts, settings.max_restarts)):
        if value > limit:
            msg = f"{value} is more than this service's limit of {limit}"
            errs = [{"loc": ["params", name], "msg": msg, "type": "value_error"}]
            raise ApiError(422, "validation", "Invalid request", f"params.{name}: {msg}", errors=errs)


def _check_memory(params: JobParams, triangles: int, settings: Settings) -> None:
    """422 when the job is estimated to need more than a job's memory budget
    (:mod:`pipeline.memory`); the worker checks again once the face sets exist."""
    need = estimate_before_facesets(triangles, params.direction_budget,
                                    restart_processes(params.restarts, settings.job_workers),
                                    rounds=runs_removal_rounds(triangles, params))
    try:
        check_budget(need, settings.estimate_budget_bytes)
    except MemoryBudgetExceeded as exc:
        raise ApiError(422, "memory-estimate", "Memory budget too small", f"{exc} (HEIGHTCUT_MEMORY_BUDGET)") from None


def job_or_404(store: Store, who: str, job_id: str) -> dict:
    """The caller's job record; 404 when it has none by that id."""
    job = store.get_job(who, job_id)
    if job is None:
        raise ApiError(404, "not-found", "Not found", f"no job {job_id}")
    return job


def finished_job(store: Store, settings: Settings, who: str, job_id: str) -> tuple[dict, str]:
    """A succeeded job and its output directory; 404 before it succeeded."""
    job = job_or_404(store, who, job_id)
    if job["status"] != "succeeded":
        raise ApiError(404, "not-ready", "No results", f"the job is {job['status']}; results exist once it succeeded")
    return job, os.path.join(settings.jobs_dir, job_id, "out")
