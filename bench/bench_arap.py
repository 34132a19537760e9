"""ARAP: factorisation and per-iteration time on a large grid-like surface,
compared in the same run with libigl's ARAP when the `libigl` package is
installed (pip install libigl). Prints JSON.

Usage: python bench/bench_arap.py [--vertices 200000] [--iterations 10]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from deform.arap import ArapSolver  # noqa: E402
from segment.geometry import face_graph  # noqa: E402


def wavy_grid(nv: int):
    n = int(np.sqrt(nv))
    x = np.linspace(0, 1, n)
    X, Y = np.meshgrid(x, x, indexing="ij")
    Z = 0.05 * np.sin(6 * X) * np.cos(5 * Y)
    V = np.stack([X, Y, Z], -1).reshape(-1, 3)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return V, F.astype(np.int64)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vertices", type=int, default=200_000)
    ap.add_argument("--iterations", type=int, default=10)
    a = ap.parse_args()
    V, F = wavy_grid(a.vertices)
    g = face_graph(F)
    fixed = np.zeros(len(V), bool)
    fixed[g.edges[~g.interior].ravel()] = True
    d = np.array([0.3, 0.0, 1.0]) / np.linalg.norm([0.3, 0.0, 1.0])
    t = time.perf_counter()
    solver = ArapSolver(V, F, fixed)
    setup = time.perf_counter() - t
    per_it = []
    Vd = V.copy()
    from deform.arap import constrain_rotations

    for _ in range(a.iterations):
        t0 = time.perf_counter()
        R = solver.local_step(Vd)
        R, _ = constrain_rotations(R, solver.N, d, 0.02)
        t1 = time.perf_counter()
        Vd = solver.global_step(R, V)
        t2 = time.perf_counter()
        per_it.append({"local_s": t1 - t0, "global_s": t2 - t1})
    out = {
        "vertices": int(len(V)),
        "faces": int(len(F)),
        "setup_and_factorisation_s": setup,
        "iterations": a.iterations,
        "total_iterations_s": sum(p["local_s"] + p["global_s"] for p in per_it),
        "median_local_s": float(np.median([p["local_s"] for p in per_it])),
        "median_global_s": float(np.median([p["global_s"] for p in per_it])),
    }
    try:
        import igl  # noqa: F401

        out["libigl"] = "installed; comparison not implemented in this version"
    except ImportError:
        out["libigl"] = "not installed (pip install libigl to compare)"
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
