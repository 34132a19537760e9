"""ARAP: factorisation and per-iteration time on a large grid-like surface,
compared in the same run with libigl's ARAP when the `libigl` package is
installed (pip install libigl). Prints JSON.

Usage: python bench/bench_arap.py [--vertices 200000] [--iterations 10] [--repeats 3]

Reports medians over ``--repeats`` runs in one process: factorisation,
``solve`` (10 iterations, tolerance 0 so all run), its local/global split, and
libigl's per-face ARAP (``ARAP_ENERGY_TYPE_ELEMENTS``) on the same mesh,
fixed vertices and targets.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numba as nb  # noqa: E402

from deform.arap import ArapOptions, ArapSolver  # noqa: E402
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


def _median_of(fn, repeats):
    ts = []
    out = None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vertices", type=int, default=200_000)
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    V, F = wavy_grid(a.vertices)
    g = face_graph(F)
    fixed = np.zeros(len(V), bool)
    fixed[g.edges[~g.interior].ravel()] = True
    # targets: boundary lifted by a smooth bump so that the solve has work to do
    targets = V.copy()
    targets[fixed, 2] += 0.1 * np.sin(np.pi * V[fixed, 0])
    d = np.array([0.3, 0.0, 1.0]) / np.linalg.norm([0.3, 0.0, 1.0])
    opts = ArapOptions(max_iter=a.iterations, tol=0.0)
    ArapSolver(V[:400], F[(F < 400).all(1)], fixed[:400]).solve(direction=d, options=opts)  # JIT warm-up

    setup_s, solver = _median_of(lambda: ArapSolver(V, F, fixed), a.repeats)
    solve_s, res = _median_of(lambda: solver.solve(direction=d, targets=targets, options=opts), a.repeats)
    # per-phase timing of one iteration sequence (same kernels as solve)
    import deform.arap as da

    m = len(F)
    Q = np.zeros((m, 4))
    Q[:, 0] = 1
    R = np.empty((m, 3, 3))
    con = np.zeros(m, bool)
    Vd = V.copy()
    Vd[fixed] = targets[fixed]
    fixed_term = solver.L_fc @ targets[solver.fixed_idx]
    loc, glo = [], []
    for _ in range(a.iterations):
        t0 = time.perf_counter()
        da._local_kernel(Vd, solver.J, solver.K, solver.W, solver.Erest, solver.N, d, True, 0.02, 40, Q, R, con)
        t1 = time.perf_counter()
        Vd = solver.global_step_fast(R, targets, fixed_term)
        t2 = time.perf_counter()
        loc.append(t1 - t0)
        glo.append(t2 - t1)
    out = {
        "vertices": int(len(V)),
        "faces": int(len(F)),
        "threads": nb.get_num_threads(),
        "setup_and_factorisation_s": setup_s,
        "iterations": a.iterations,
        "solve_s": solve_s,
        "per_iteration_s": solve_s / a.iterations,
        "median_local_s": float(np.median(loc)),
        "median_global_s": float(np.median(glo)),
        "energy_first_last": [res.energy[0], res.energy[-1]],
    }
    try:
        import igl

        b = np.flatnonzero(fixed).astype(np.int32)
        data = igl.ARAPData()
        data.max_iter = a.iterations
        data.energy = igl.ARAP_ENERGY_TYPE_ELEMENTS  # per-face rotations, as ours

        def pre():
            igl.arap_precomputation(V, F, 3, b, data)

        igl_setup, _ = _median_of(pre, a.repeats)
        bc = targets[b]
        igl_solve, U = _median_of(lambda: igl.arap_solve(bc, data, V.copy()), a.repeats)
        out["libigl"] = {
            "energy_type": "ELEMENTS (per face)", "setup_s": igl_setup, "solve_s": igl_solve,
            "per_iteration_s": igl_solve / a.iterations,
            "our_speedup_solve": igl_solve / solve_s,
            "unconstrained_note": "libigl has no direction constraint; ours runs the constrained local step",
        }
    except ImportError:
        out["libigl"] = "not installed (pip install libigl to compare)"
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
