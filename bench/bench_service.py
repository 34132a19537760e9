"""Service benchmarks: polling latency under load, and large-upload memory.

1. While two jobs run, ``--clients`` concurrent clients poll ``GET /v1/jobs/{id}``
   for ``--seconds``: p50/p99 latency and error count (target p99 < 50 ms).
2. Uploads of binary STLs of 10 MB and 100 MB: wall time and the server
   process's peak RSS (VmHWM) before and after; the upload path streams to disk
   and parsing runs in a separate process, so the server's peak must not grow
   with the upload size.

Prints one JSON object. Usage: ``python bench/bench_service.py [--clients 100] [--seconds 10]``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
import time

import httpx
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from service_helpers import LiveServer  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def proc_status_kb(pid: int, key: str) -> int:
    """A ``/proc/<pid>/status`` field in kB (``VmHWM`` peak, ``VmRSS`` current)."""
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return -1


def write_stl(path: str, n_tri: int, rng: np.random.Generator) -> None:
    """A binary STL of ``n_tri`` small random triangles (valid, non-degenerate)."""
    rec = np.zeros(n_tri, dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    c = rng.random((n_tri, 3), dtype=np.float32) * 100
    rec["v"] = c[:, None, :] + rng.random((n_tri, 3, 3), dtype=np.float32)
    with open(path, "wb") as fh:
        fh.write(b"\0" * 80 + np.uint32(n_tri).tobytes())
        rec.tofile(fh)


async def poll(url: str, headers: dict, job_ids: list[str], clients: int, seconds: float, interval: float) -> dict:
    """``clients`` keep-alive connections, each polling one job every ``interval`` seconds.

    The client speaks HTTP/1.1 over raw asyncio streams: a Python HTTP library
    (httpx) costs several ms of CPU per request, which on 2 cores would
    measure the client instead of the server.
    """
    host, port = url.split("//")[1].split(":")
    lat: list[float] = []
    errors = 0
    stop = time.perf_counter() + seconds
    hdr = "".join(f"{k}: {v}\r\n" for k, v in headers.items())

    async def one(i: int):
        nonlocal errors
        req = (f"GET /v1/jobs/{job_ids[i % len(job_ids)]} HTTP/1.1\r\nHost: {host}\r\n{hdr}\r\n").encode()
        reader, writer = await asyncio.open_connection(host, int(port))
        await asyncio.sleep(interval * i / clients)  # spread the clients over one interval
        while time.perf_counter() < stop:
            t = time.perf_counter()
            try:
                writer.write(req)
                head = await reader.readuntil(b"\r\n\r\n")
                status = int(head.split(b" ", 2)[1])
                n = 0
                for line in head.split(b"\r\n"):
                    if line.lower().startswith(b"content-length:"):
                        n = int(line.split(b":")[1])
                await reader.readexactly(n)
                ok = status == 200
            except (OSError, asyncio.IncompleteReadError, ValueError):
                ok = False
                reader, writer = await asyncio.open_connection(host, int(port))
            lat.append(time.perf_counter() - t)
            errors += not ok
            await asyncio.sleep(max(0.0, interval - (time.perf_counter() - t)))
        writer.close()

    await asyncio.gather(*(one(i) for i in range(clients)))
    lat_ms = np.array(lat) * 1e3
    return {
        "requests": len(lat),
        "errors": errors,
        "p50_ms": float(np.percentile(lat_ms, 50)),
        "p90_ms": float(np.percentile(lat_ms, 90)),
        "p99_ms": float(np.percentile(lat_ms, 99)),
        "max_ms": float(lat_ms.max()),
        "rps": len(lat) / seconds,
    }


def cpu_s(pid: int) -> float:
    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument(
        "--interval",
        type=float,
        nargs="+",
        default=[1.0, 0.5, 0.1],
        help="pause of each client between two polls, seconds (one run per value)",
    )
    ap.add_argument("--upload-mb", type=int, nargs="*", default=[10, 100])
    ns = ap.parse_args()
    out: dict = {"machine_cores": os.cpu_count()}
    with tempfile.TemporaryDirectory() as d:
        srv = LiveServer(os.path.join(d, "data"), workers=2)
        os.makedirs(srv.data_dir)
        key = srv.create_key()
        srv.start()
        h = {"Authorization": f"Bearer {key}"}
        try:
            with httpx.Client(base_url=srv.url, headers=h, timeout=600) as c:
                with open(os.path.join(ROOT, "tests", "data", "stanford-bunny.obj"), "rb") as fh:
                    mid = c.post("/v1/meshes", content=fh.read()).json()["id"]
                jobs = [
                    c.post("/v1/jobs", json={"mesh_id": mid, "params": {"directions": 600, "seed": s}}).json()["id"]
                    for s in range(2)
                ]
                t0 = time.monotonic()
                while any(c.get(f"/v1/jobs/{j}").json()["status"] != "running" for j in jobs):
                    time.sleep(0.2)
                    if time.monotonic() - t0 > 60:
                        raise RuntimeError("jobs did not start")
                baseline = asyncio.run(poll(srv.url, h, jobs, 1, 3.0, 0.05))
                loaded = {}
                for iv in ns.interval:
                    c0 = cpu_s(srv.proc.pid)
                    loaded[str(iv)] = r = asyncio.run(poll(srv.url, h, jobs, ns.clients, ns.seconds, iv))
                    r["server_cpu_ms_per_request"] = (cpu_s(srv.proc.pid) - c0) / max(1, r["requests"]) * 1e3
                states = [c.get(f"/v1/jobs/{j}").json()["status"] for j in jobs]
                for j in jobs:
                    c.post(f"/v1/jobs/{j}/cancel")
                out["polling"] = {
                    "clients": ns.clients,
                    "seconds": ns.seconds,
                    "jobs_running_at_end": states,
                    "single_client": baseline,
                    "loaded_by_interval_s": loaded,
                    "target_p99_ms": 50,
                }
                pid = srv.proc.pid
                uploads = []
                rng = np.random.default_rng(0)
                for mb in ns.upload_mb:
                    path = os.path.join(d, f"u{mb}.stl")
                    n = (mb * 1_000_000 - 84) // 50
                    write_stl(path, n, rng)
                    before_hwm, before_rss = proc_status_kb(pid, "VmHWM"), proc_status_kb(pid, "VmRSS")
                    t = time.perf_counter()
                    with open(path, "rb") as fh:
                        resp = c.post("/v1/meshes", content=fh, headers={"Content-Type": "model/stl"})
                    wall = time.perf_counter() - t
                    uploads.append(
                        {
                            "mb": mb,
                            "triangles": n,
                            "status": resp.status_code,
                            "seconds": wall,
                            "server_hwm_mb_before": before_hwm / 1024,
                            "server_hwm_mb_after": proc_status_kb(pid, "VmHWM") / 1024,
                            "server_rss_mb_before": before_rss / 1024,
                            "server_rss_mb_after": proc_status_kb(pid, "VmRSS") / 1024,
                            "detail": resp.json().get("detail") if resp.status_code >= 400 else None,
                        }
                    )
                    os.unlink(path)
                out["uploads"] = uploads
        finally:
            srv.stop()
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
