"""Alpha-expansion against the exact minimum of the same energy (issue: optimality).

Each shared mesh is decimated to ``--faces`` triangles, face sets are computed
for ``--directions`` directions, and the energy (Sec. 5.1) is minimised twice:
by alpha-expansion with label costs (``--restarts``, default configuration)
and exactly by integer programming (``segment.exact``, SciPy/HiGHS, time
limit ``--time-limit`` s). Printed per instance (JSON): both energies, the gap
(expansion - optimum) / optimum, or, when HiGHS stops at its time limit, the
gap to its lower bound (an upper bound on the true gap), hard violations,
labels used, and times. Run for the default label cost and for a small one
(where seams, not label counts, dominate). Where HiGHS proves that no labeling
satisfies every hard term, expansion's remaining violations are unavoidable
and no gap is printed.

Usage: python bench/bench_optimality.py [--faces 1000] [--directions 30] [--time-limit 180]
       [--lambdas 1000 1] [--restarts 4] [--meshes spot.obj cow.obj fandisk.obj]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

from pipeline.meshio import load_mesh  # noqa: E402
from segment.directions import DirectionOptions  # noqa: E402
from segment.energy import EnergyOptions, SegmentationProblem  # noqa: E402
from segment.exact import exact_minimum  # noqa: E402
from segment.expansion import ExpansionOptions, minimize  # noqa: E402
from segment.facesets import FaceSetOptions, compute_face_sets  # noqa: E402
from segment.geometry import face_graph  # noqa: E402


def decimated(name: str, faces: int):
    import trimesh

    m = load_mesh(os.path.join(HERE, "..", "tests", "data", name))
    t = trimesh.Trimesh(m.V_unit, m.F).simplify_quadric_decimation(face_count=faces)
    t.remove_unreferenced_vertices()
    return np.asarray(t.vertices, dtype=np.float64), np.asarray(t.faces, dtype=np.int64)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--faces", type=int, nargs="+", default=[500, 1000])
    ap.add_argument("--directions", type=int, default=30)
    ap.add_argument("--time-limit", type=float, default=120.0)
    ap.add_argument("--restarts", type=int, default=4)
    ap.add_argument("--lambdas", type=float, nargs="+", default=[1000.0, 1.0])
    ap.add_argument(
        "--meshes", nargs="+", default=["fandisk.obj", "rocker-arm.obj", "homer.obj", "spot.obj", "cow.obj"]
    )
    a = ap.parse_args()
    rows = []
    for name, nf in [(m, f) for m in a.meshes for f in a.faces]:
        V, F = decimated(name, nf)
        fs = compute_face_sets(
            V,
            F,
            FaceSetOptions(sampling=DirectionOptions(budget=a.directions), workers=1),
            rng=np.random.default_rng(0),
        )
        for lam in a.lambdas:
            p = SegmentationProblem(V, F, face_graph(F), fs, EnergyOptions(label_cost=lam))
            t = time.perf_counter()
            res = minimize(p, ExpansionOptions(restarts=a.restarts, workers=2, seed=0))
            t_exp = time.perf_counter() - t
            e = res.best.energy
            t = time.perf_counter()
            ex = exact_minimum(p, time_limit=a.time_limit)
            t_ex = time.perf_counter() - t
            e_exp = e.seam + e.label_cost
            ref = ex.energy if ex.optimal else ex.lower_bound
            infeasible = "infeasible" in ex.status
            gap = None if (ref is None or e.hard_violations or ref <= 0) else (e_exp - ref) / ref
            row = {
                "mesh": name,
                "faces": int(len(F)),
                "labels": int(p.L),
                "lambda": lam,
                "expansion": {
                    "energy": e_exp,
                    "hard_violations": e.hard_violations,
                    "labels_used": int(len(np.unique(res.best.labels))),
                    "seconds": t_exp,
                    "per_restart": [round(r.energy.seam + r.energy.label_cost, 4) for r in res.runs],
                },
                "exact": {
                    "energy": ex.energy,
                    "lower_bound": ex.lower_bound,
                    "optimal": ex.optimal,
                    "status": ex.status,
                    "labels_used": None if ex.labels is None else int(len(np.unique(ex.labels))),
                    "seconds": t_ex,
                    "variables": ex.variables,
                    "constraints": ex.constraints,
                },
                "gap": gap,
                "gap_kind": (
                    "none: no labeling satisfies every hard term"
                    if infeasible
                    else "to optimum"
                    if ex.optimal
                    else "to lower bound (upper bound on the gap)"
                ),
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    gaps = [r["gap"] for r in rows if r["gap"] is not None]
    print(
        json.dumps(
            {
                "bench": "optimality",
                "rows": len(rows),
                "median_gap": float(np.median(gaps)) if gaps else None,
                "max_gap": float(max(gaps)) if gaps else None,
            }
        )
    )


if __name__ == "__main__":
    main()
