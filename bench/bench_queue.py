"""Distributed-mode throughput: small jobs per minute with 1, 2 and 4 worker processes.

Starts private PostgreSQL and Redis (as the tests do), one API node
(``serve --no-workers``) and N ``heightcut worker`` processes, submits
``--jobs`` small jobs (a cube, 20 directions) at once and reports jobs per
minute and queue latency (submit to start, from the job records) p50/p99.
Prints JSON and writes ``bench/out/queue.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import httpx
import numpy as np
import trimesh

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))
from service_helpers import LiveServer, WorkerProc, wait_for  # noqa: E402
from services import PrivatePostgres, PrivateRedis  # noqa: E402

PARAMS = {"directions": 20, "restarts": 1, "arap_iterations": 3}


def run(n_workers: int, n_jobs: int) -> dict:
    pg, rd = PrivatePostgres(), None
    pg.start()
    rd = PrivateRedis()
    d = tempfile.mkdtemp()
    env = {"HEIGHTCUT_DATABASE_URL": pg.url, "HEIGHTCUT_QUEUE_URL": rd.url,
           "HEIGHTCUT_ARTIFACT_STORE": os.path.join(d, "shared"), "HEIGHTCUT_MAX_ACTIVE_JOBS": "1000"}
    api = LiveServer(os.path.join(d, "api"), no_workers=True, env=env)
    os.makedirs(api.data_dir)
    api.start()
    key = api.create_key()
    workers = [WorkerProc(os.path.join(d, f"w{i}"), env) for i in range(n_workers)]
    try:
        with httpx.Client(base_url=api.url, headers={"Authorization": f"Bearer {key}"}, timeout=60) as c:
            mid = c.post("/v1/meshes", content=trimesh.creation.box().export(file_type="stl")).json()["id"]
            time.sleep(2.0)  # let the workers start and import
            t0 = time.time()
            ids = [c.post("/v1/jobs", json={"mesh_id": mid, "params": {**PARAMS, "seed": i}}).json()["id"]
                   for i in range(n_jobs)]
            final = [wait_for(c, j, timeout=900) for j in ids]
            wall = time.time() - t0
            # idle-queue latency: one job at a time, each submitted to idle workers
            idle_ids = []
            for i in range(8):
                j = c.post("/v1/jobs", json={"mesh_id": mid, "params": {**PARAMS, "seed": 1000 + i}}).json()["id"]
                wait_for(c, j, timeout=300)
                idle_ids.append(j)
        import sqlalchemy as sa

        with sa.create_engine(pg.url).connect() as conn:
            all_rows = conn.execute(sa.text("SELECT id, created_at, started_at, finished_at FROM jobs")).all()
        rows = [r[1:] for r in all_rows if r[0] in set(ids)]
        idle = np.array([(r[2] - r[1]) for r in all_rows if r[0] in set(idle_ids)]) * 1e3
        q = np.array([(s - c0) for c0, s, _ in rows]) * 1e3
        run_s = np.array([(f - s) for _, s, f in rows])
        return {
            "workers": n_workers, "jobs": n_jobs,
            "succeeded": sum(f["status"] == "succeeded" for f in final),
            "wall_s": wall, "jobs_per_min": 60 * n_jobs / wall,
            "queue_latency_ms_p50": float(np.percentile(q, 50)), "queue_latency_ms_p99": float(np.percentile(q, 99)),
            "job_run_s_median": float(np.median(run_s)),
            "idle_queue_latency_ms_p50": float(np.percentile(idle, 50)),
            "idle_queue_latency_ms_p99": float(np.percentile(idle, 99)),
        }
    finally:
        for w in workers:
            w.stop()
        api.stop()
        rd.destroy()
        pg.destroy()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=16)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    ns = ap.parse_args()
    results = [run(n, ns.jobs) for n in ns.workers]
    out = {"machine_cores": os.cpu_count(), "params": PARAMS, "results": results,
           "note": "queue latency includes waiting for a free worker (all jobs are submitted at once)"}
    print(json.dumps(out, indent=2))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        os.makedirs(os.path.join(HERE, "out"), exist_ok=True)
        fig, ax = plt.subplots(figsize=(5, 3.2))
        ax.plot([r["workers"] for r in results], [r["jobs_per_min"] for r in results], "o-")
        ax.set_xlabel("worker processes")
        ax.set_ylabel("small jobs / minute")
        ax.set_title(f"heightcut throughput, {os.cpu_count()} cores")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(os.path.join(HERE, "out", "queue.png"), dpi=120)
    except ImportError:
        pass


if __name__ == "__main__":
    main()
