"""JSON bodies the service returns: jobs, meshes and RFC 9457 problems.

Shared by the API routes and the worker (the webhook carries the same job
body as ``GET /v1/jobs/{id}``).
"""

from __future__ import annotations

import json
import time

from pipeline.params import stored_params
from pipeline.progress import overall_percent

PROBLEM_BASE = "https://heightcut.dev/problems/"


def rfc3339(t: float | None) -> str | None:
    """A Unix time as RFC 3339 UTC with milliseconds, or None."""
    if t is None:
        return None
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t)) + f".{int((t % 1) * 1000):03d}Z"


def problem(kind: str, title: str, status: int, detail: str) -> dict:
    """An RFC 9457 problem object."""
    return {"type": f"{PROBLEM_BASE}{kind}", "title": title, "status": status, "detail": detail}


def job_view(job: dict, base_url: str = "") -> dict:
    """The API's body of a job record; links and artifact URLs are relative, or
    absolute under ``base_url`` (the webhook's, from ``public_base_url``)."""
    base = f"{base_url.rstrip('/')}/v1/jobs/{job['id']}"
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
        "params": stored_params(json.loads(job["params"])),
        "progress": {
            "stage": job.get("stage"), "percent": float(job.get("percent") or 0.0),
            "overall_percent": overall_percent(job.get("stage"), float(job.get("percent") or 0.0), job.get("status")),
            "message": job.get("message"), "updated_at": rfc3339(job.get("progress_at")),
        },
        "attempts": int(job.get("attempts") or 0),
        "created_at": rfc3339(job["created_at"]),
        "started_at": rfc3339(job.get("started_at")),
        "finished_at": rfc3339(job.get("finished_at")),
        "error": json.loads(job["error"]) if job.get("error") else None,
        "artifacts": arts,
        "callback_url": job.get("callback_url"),
        "callback_status": job.get("callback_status"),
        "from_job": job.get("from_job"),
        "verdict": json.loads(job["verdict"]) if job.get("verdict") else None,
        "links": links,
    }


def mesh_view(row: dict) -> dict:
    """The API's body of a mesh record."""
    s = json.loads(row["summary"])
    return {
        "id": row["id"], "sha256": row["sha256"], "format": row["format"], "size_bytes": row["size_bytes"],
        "triangles": s["triangles"], "vertices": s["vertices"], "bounding_box": s["bounding_box"],
        "bodies": s["bodies"], "watertight": s["watertight"], "created_at": rfc3339(row["created_at"]),
    }
