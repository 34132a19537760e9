"""One job attempt in its own process (started by :func:`app.worker.supervise`).

Loads the job's mesh and params from the job record, runs the pipeline into
the attempt's work directory and writes progress into the job record (at most
a few times per second). Exit codes: 0 success; 2 refused input or params
(``_error.json`` holds the problem); 1 unexpected error (``_error.json`` and
``_log.txt``). The supervisor decides what the job record says.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import traceback

from app.views import problem
from app.worker import EXIT_ERROR, EXIT_INPUT, EXIT_MEMORY, EXIT_TRANSIENT, memory_problem


class DbProgress:
    """``progress(stage, fraction, message)`` writing to the job record, throttled."""

    def __init__(self, store, job_id: str, lease: str, min_interval: float = 0.25):
        self.store, self.job_id, self.lease = store, job_id, lease
        self.min_interval = min_interval
        self.stage: str | None = None
        self.last = 0.0
        self.last_pct = -1.0

    def __call__(self, stage: str, fraction: float, message: str = "") -> None:
        pct = round(100.0 * max(0.0, min(1.0, fraction)), 1)
        now = time.monotonic()
        if stage == self.stage and (now - self.last < self.min_interval or pct == self.last_pct) and pct < 100:
            return
        self.stage, self.last, self.last_pct = stage, now, pct
        try:
            self.store.set_progress(self.job_id, self.lease, stage, pct, message)
        except Exception:  # progress is best effort; the supervisor keeps the lease
            pass


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="heightcut-jobrun")
    ap.add_argument("--job", required=True)
    ap.add_argument("--lease", required=True)
    ap.add_argument("--work", required=True)
    ns = ap.parse_args(argv)

    def fail(code: int, err: dict) -> int:
        with open(os.path.join(ns.work, "_error.json"), "w") as fh:
            json.dump(err, fh)
        return code

    limit = 0
    try:
        import sqlalchemy as sa

        from app.db import Store
        from app.settings import Settings
        from pipeline.meshio import MeshError, load_mesh
        from pipeline.params import JobParams, stored_params
        from pipeline.run import run_pipeline

        settings = Settings.from_env()
        store = Store(settings.db_url)
        try:
            job = store.get_job(None, ns.job)
            mesh_row = store.get_mesh(None, job["mesh_id"]) if job is not None else None
        except sa.exc.SQLAlchemyError as exc:
            print(f"database unreachable: {exc}", file=sys.stderr)
            return EXIT_TRANSIENT
        if job is None:
            return fail(EXIT_INPUT, problem("not-found", "Job not found", 404, f"job {ns.job} no longer exists"))
        if mesh_row is None:
            return fail(
                EXIT_INPUT, problem("not-found", "Mesh not found", 404, f"mesh {job['mesh_id']} no longer exists")
            )
        params = JobParams(**stored_params(json.loads(job["params"])))
        limit = settings.job_memory_bytes  # the supervisor watches the tree against it
        progress = DbProgress(store, ns.job, ns.lease)
        progress("load", 0.0, "loading mesh")
        try:
            mesh = load_mesh(mesh_row["path"], max_triangles=settings.max_triangles)
        except MeshError as exc:
            return fail(EXIT_INPUT, problem("invalid-mesh", "Invalid mesh", 422, str(exc)))
        progress("load", 1.0, f"{len(mesh.F)} triangles")
        try:
            prev = os.path.join(settings.jobs_dir, job["from_job"], "out") if job.get("from_job") else None
            run_pipeline(mesh, params, ns.work, until="mold", progress=progress, previous_dir=prev,
                         workers=settings.job_workers, memory_budget=settings.estimate_budget_bytes)
        except ValueError as exc:
            from pipeline.memory import MemoryBudgetExceeded
            from segment.constraints import InfeasibleConstraints

            if isinstance(exc, MemoryBudgetExceeded):  # deterministic: refused, not retried
                return fail(EXIT_MEMORY, problem("memory-estimate", "Memory budget too small", 422,
                                                 f"{exc} (HEIGHTCUT_MEMORY_BUDGET)"))
            if isinstance(exc, InfeasibleConstraints):
                return fail(EXIT_INPUT, problem("infeasible-constraints", "Infeasible constraints", 422, str(exc)))
            return fail(EXIT_INPUT, problem("invalid-input", "Invalid input", 422, str(exc).splitlines()[0]))
        return 0
    except MemoryError:  # the machine itself ran out
        return fail(EXIT_MEMORY, memory_problem(limit))
    except Exception:
        ref = f"{ns.job}/{os.path.basename(ns.work)}"
        print(f"internal error, reference {ref}", file=sys.stderr)
        traceback.print_exc()
        return fail(EXIT_ERROR, problem("internal", "Internal error", 500,
                                        f"an internal error stopped the job; the operator's log has the details "
                                        f"(reference {ref})"))


if __name__ == "__main__":
    sys.exit(main())
