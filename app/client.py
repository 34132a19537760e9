"""A small Python client for the heightcut HTTP API (standard library only).

Example::

    from app.client import Client

    hc = Client("http://127.0.0.1:8000", api_key="hck_...")
    mesh = hc.upload("cow.stl")
    job = hc.create_job(mesh["id"], {"direction_budget": 300})
    done = hc.wait(job["id"], progress=lambda j: print(j["progress"]["overall_percent"]))
    if done["verdict"]["manufacturable"]:
        hc.download_bundle(job["id"], "cow-mold.zip")

Every error answer raises :class:`ApiError` with the problem+json body.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import urllib.error
import urllib.request
import uuid
from collections.abc import Callable
from typing import Any

#: Job statuses after which nothing changes.
TERMINAL = ("succeeded", "failed", "canceled")


class ApiError(RuntimeError):
    """An error answer of the API.

    Attributes
    ----------
    status : int
        HTTP status.
    problem : dict
        The RFC 9457 body (``type``, ``title``, ``detail``, ...), or ``{"detail": text}``.
    """

    def __init__(self, status: int, problem: dict):
        super().__init__(f"{status}: {problem.get('detail') or problem.get('title') or 'error'}")
        self.status, self.problem = status, problem


class Client:
    """The API of one server, as one API key.

    Parameters
    ----------
    base_url : str
        ``http(s)://host:port`` of the server.
    api_key : str, optional
        ``hck_...``; omit for a server started with ``--no-auth``.
    timeout : float
        Seconds per request.
    """

    def __init__(self, base_url: str, api_key: str | None = None, timeout: float = 60.0):
        self.base_url = base_url.rstrip("/")
        self.api_key = api_key
        self.timeout = timeout

    # ------------------------------------------------------------ requests
    def _request(self, method: str, path: str, body: bytes | None = None, headers: dict | None = None):
        h = {"Accept": "application/json", **(headers or {})}
        if self.api_key:
            h["Authorization"] = f"Bearer {self.api_key}"
        req = urllib.request.Request(self.base_url + path, data=body, method=method, headers=h)
        try:
            return urllib.request.urlopen(req, timeout=self.timeout)  # noqa: S310 (the caller's own server)
        except urllib.error.HTTPError as exc:
            raw = exc.read()
            try:
                problem = json.loads(raw)
            except ValueError:
                problem = {"detail": raw.decode("utf-8", "replace")[:500]}
            raise ApiError(exc.code, problem) from None

    def _json(self, method: str, path: str, payload: Any = None, headers: dict | None = None) -> Any:
        body = None if payload is None else json.dumps(payload).encode()
        hdr = {"Content-Type": "application/json", **(headers or {})} if body is not None else headers
        with self._request(method, path, body, hdr) as r:
            return json.loads(r.read() or b"null")

    # -------------------------------------------------------------- meshes
    def upload(self, mesh: str | bytes) -> dict:
        """Upload a mesh file (path or bytes); the mesh's summary. The same bytes give the stored mesh."""
        if isinstance(mesh, bytes):
            data = mesh
        else:
            with open(mesh, "rb") as fh:
                data = fh.read()
        with self._request("POST", "/v1/meshes", data, {"Content-Type": "application/octet-stream"}) as r:
            return json.loads(r.read())

    def sample(self, name: str = "spot.obj") -> bytes:
        """A sample mesh shipped with the server."""
        with self._request("GET", f"/v1/samples/{name}") as r:
            return r.read()

    # ---------------------------------------------------------------- jobs
    def create_job(self, mesh_id: str, params: dict | None = None, callback_url: str | None = None,
                   idempotency_key: str | None = None) -> dict:
        """Create a job; a fresh idempotency key unless one is given (pass the same one to retry safely)."""
        body: dict[str, Any] = {"mesh_id": mesh_id, "params": params or {}}
        if callback_url:
            body["callback_url"] = callback_url
        key = idempotency_key or f"client-{uuid.uuid4().hex}"
        return self._json("POST", "/v1/jobs", body, {"Idempotency-Key": key})

    def job(self, job_id: str) -> dict:
        """A job's status, progress, verdict and artifacts."""
        return self._json("GET", f"/v1/jobs/{job_id}")

    def cancel(self, job_id: str) -> dict:
        return self._json("POST", f"/v1/jobs/{job_id}/cancel")

    def wait(self, job_id: str, poll_s: float = 2.0, timeout_s: float = 3600.0,
             progress: Callable[[dict], None] | None = None) -> dict:
        """Poll until the job is succeeded, failed or canceled; ``progress(job)`` after every poll.

        Raises
        ------
        TimeoutError
            Still running after ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            job = self.job(job_id)
            if progress is not None:
                progress(job)
            if job["status"] in TERMINAL:
                return job
            if time.monotonic() > deadline:
                raise TimeoutError(f"job {job_id} is still {job['status']} after {timeout_s:g} s")
            time.sleep(poll_s)

    # ----------------------------------------------------------- downloads
    def report(self, job_id: str) -> dict:
        """report.json of a succeeded job."""
        return self._json("GET", f"/v1/jobs/{job_id}/report")

    def download(self, job_id: str, name: str, dest: str) -> str:
        """Save one artifact (e.g. ``pieces/piece_00.stl``) to ``dest``, checking its sha256."""
        job = self.job(job_id)
        want = {a["name"]: a["sha256"] for a in job.get("artifacts", [])}
        self._save(f"/v1/jobs/{job_id}/artifacts/{name}", dest, want.get(name))
        return dest

    def download_bundle(self, job_id: str, dest: str) -> str:
        """Save every artifact of a succeeded job as one zip."""
        self._save(f"/v1/jobs/{job_id}/bundle.zip", dest, None)
        return dest

    def _save(self, path: str, dest: str, sha256: str | None) -> None:
        h = hashlib.sha256()
        tmp = f"{dest}.part"
        with self._request("GET", path) as r, open(tmp, "wb") as fh:
            for chunk in iter(lambda: r.read(1 << 20), b""):
                fh.write(chunk)
                h.update(chunk)
        if sha256 is not None and h.hexdigest() != sha256:
            os.unlink(tmp)
            raise ApiError(502, {"detail": f"{path}: sha256 {h.hexdigest()} differs from the job's {sha256}"})
        os.replace(tmp, dest)
