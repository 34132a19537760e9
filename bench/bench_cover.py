"""How few labels could any labeling use? Set-cover bounds on the face sets (issue 18).

Every face takes a label whose face set holds it (Sec. 4, Eq. 1), so the
number of labels a labeling uses is at least the size of the smallest cover
of the faces by face sets, and a mold has at least that many pieces. This
script computes the face sets of each shared mesh with the defaults of
``run`` (scaled to ``--size`` mm, as ``bench_quality.py`` does) and solves
that cover twice with SciPy's HiGHS:

- ``members``: a face may be covered by any set holding it, marked
  (flipped or occluded, to be fixed by the deformation) or not;
- ``unmarked``: only by a set in which it is neither flipped nor occluded,
  as a labeling needs when the deformation may not move anything.

For each it prints the LP relaxation's optimum, the greedy cover, the best
cover found (greedy or the integer program's, within ``--time-limit`` s) and
the proven lower bound, as JSON.
The labels a run uses lie above the ``members`` bound; the gap to the
``unmarked`` bound is what the deformation and the relaxation of Sec. 4.1
must make up. Seams, the shell constraint and removal only add labels.

Usage: python bench/bench_cover.py [--only cow,homer] [--meshes DIR] [--time-limit 60] [--size MM]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import scipy.sparse as sp
from scipy.optimize import Bounds, LinearConstraint, linprog, milp

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

from pipeline.meshio import load_mesh  # noqa: E402
from pipeline.params import JobParams  # noqa: E402
from pipeline.run import run_pipeline  # noqa: E402
from segment.facesets import FaceSets  # noqa: E402


def cover_matrix(fs: FaceSets, m: int, unmarked: bool) -> sp.csr_matrix:
    """(m, L) 0/1: face f may take label l (only where unmarked, if asked)."""
    col = np.repeat(np.arange(len(fs.label_directions)), np.diff(fs.members_indptr))
    keep = ~fs.marked if unmarked else np.ones(len(fs.members), dtype=bool)
    return sp.csr_matrix((np.ones(int(keep.sum())), (fs.members[keep].astype(np.int64), col[keep])),
                         shape=(m, len(fs.label_directions)))


def greedy_cover(A: sp.csr_matrix) -> int:
    """Size of the greedy cover (the set covering most uncovered faces first)."""
    At = A.T.tocsr()
    left = np.ones(A.shape[0])
    n = 0
    while left.any():
        j = int(np.argmax(At @ left))
        left[At.indices[At.indptr[j]:At.indptr[j + 1]]] = 0.0
        n += 1
    return n


def cover_bounds(A: sp.csr_matrix, time_limit: float) -> dict:
    """LP optimum, best integer cover and its proven lower bound, of the faces A covers."""
    covered = np.asarray(A.sum(1)).ravel() > 0
    A = A[covered]
    L = A.shape[1]
    t = time.perf_counter()
    lp = linprog(np.ones(L), A_ub=-A, b_ub=-np.ones(A.shape[0]), bounds=(0, 1), method="highs")
    ip = milp(np.ones(L), constraints=LinearConstraint(A, lb=1), integrality=np.ones(L), bounds=Bounds(0, 1),
              options={"time_limit": time_limit})
    greedy = greedy_cover(A)
    best = greedy if ip.x is None else min(greedy, round(float(ip.fun)))
    bound = int(np.ceil(max(lp.fun, getattr(ip, "mip_dual_bound", 0.0) or 0.0) - 1e-6))
    return {"uncoverable_faces": int((~covered).sum()), "lp": float(lp.fun), "greedy_cover": greedy,
            "best_cover": best, "lower_bound": bound, "proven_optimal": bool(ip.status == 0 or best == bound),
            "seconds": time.perf_counter() - t}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--meshes", default=os.path.join(HERE, "..", "..", "shared", "meshes"))
    ap.add_argument("--only", help="comma-separated file stems")
    ap.add_argument("--time-limit", type=float, default=60.0, help="per integer program, s")
    ap.add_argument("--size", type=float, default=100.0, help="longest side, mm (0: the mesh's own units)")
    a = ap.parse_args()
    only = set(a.only.split(",")) if a.only else None
    params = JobParams(target_size=a.size) if a.size else JobParams()
    rows = {}
    for f in sorted(os.listdir(a.meshes)):
        name = os.path.splitext(f)[0]
        if not f.endswith((".obj", ".ply", ".stl", ".off")) or (only and name not in only):
            continue
        mesh = load_mesh(os.path.join(a.meshes, f))
        res = run_pipeline(mesh, params, f"/tmp/bench-cover-{os.getpid()}/{name}", until="facesets")
        fs, m = res.facesets.facesets, len(res.mesh.F)
        rows[name] = {"faces": m, "face_sets": len(fs.label_directions),
                      **{kind: cover_bounds(cover_matrix(fs, m, kind == "unmarked"), a.time_limit)
                         for kind in ("members", "unmarked")}}
        print(json.dumps({name: rows[name]}), file=sys.stderr)
    print(json.dumps({"bench": "cover", "size_mm": a.size, "time_limit_s": a.time_limit, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
