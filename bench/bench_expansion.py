"""Alpha-expansion strategies: flat (full resolution) vs multilevel (coarse clusters
+ refinement near seams), same face sets and restarts, in one process.

Prints per mesh: time, energy (hard violations, finite part), pieces, and the
multilevel/flat ratio of the finite energy; per restart (violations, finite
energy, refined). ``--big N`` adds a multilevel-only run on the bunny
Loop-subdivided and decimated to about N faces (flat does not fit in minutes),
with the seconds of the problem build and of each optimizer phase; the
labeling target (issue 3) is ``problem_s + seconds`` at 400k faces x 600
directions with the default 4 restarts.
``--big N --coarse-only`` times just the stages up to the coarse level there (problem
build, clustering, coarse expansion with and without new-label healing moves).

Usage: python bench/bench_expansion.py [--directions 100] [--restarts 4]
       [--big 400000 --big-directions 600 [--coarse-only]]
       python bench/bench_expansion.py --meshes --big 400000   (the 400k target alone)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

from pipeline.meshio import load_mesh  # noqa: E402
from segment.directions import DirectionOptions  # noqa: E402
from segment.energy import EnergyOptions, SegmentationProblem  # noqa: E402
from segment.expansion import ExpansionOptions, minimize  # noqa: E402
from segment.expansion.multilevel import CLUSTER_SIZE  # noqa: E402
from segment.facesets import FaceSetOptions, compute_face_sets  # noqa: E402
from segment.geometry import face_graph  # noqa: E402


def run(V, F, directions, restarts, strategies):
    t = time.perf_counter()
    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=directions)))
    t_fs = time.perf_counter() - t
    t = time.perf_counter()
    p = SegmentationProblem(V, F, face_graph(F), fs, EnergyOptions())
    out = {"faces": len(F), "labels": int(p.L), "facesets_s": t_fs, "problem_s": time.perf_counter() - t}
    for s in strategies:
        t = time.perf_counter()
        r = minimize(p, ExpansionOptions(restarts=restarts, workers=2, strategy=s))
        e = r.best.energy
        out[s] = {
            "seconds": time.perf_counter() - t,
            "phases_s": r.timings_s,
            "hard_violations": e.hard_violations,
            "finite_energy": e.seam + e.label_cost,
            "seam": e.seam,
            "labels_used": int(e.label_cost / 1000),
            "per_restart": [
                (x.energy.hard_violations, round(x.energy.seam + x.energy.label_cost, 3), x.refined) for x in r.runs
            ],
        }
    if "flat" in out and "multilevel" in out:
        out["finite_energy_ratio_multilevel_over_flat"] = (
            out["multilevel"]["finite_energy"] / out["flat"]["finite_energy"]
        )
        out["speedup"] = out["flat"]["seconds"] / out["multilevel"]["seconds"]
    return out


def coarse_stages(V, F, directions, seed=1):
    """Seconds per stage up to the coarse level, one restart's coarse run with
    the default coarse_heal_limit (0) and with every healing move (None)."""
    import numpy as np

    from segment.coarse import CoarseProblem, cluster_faces
    from segment.expansion import greedy_labels, run_expansion

    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=directions)))
    out = {"faces": len(F), "labels": int(fs.n_labels)}
    t = time.perf_counter()
    p = SegmentationProblem(V, F, face_graph(F), fs, EnergyOptions())
    out["problem_s"] = time.perf_counter() - t
    t = time.perf_counter()
    c = CoarseProblem(p, cluster_faces(p, CLUSTER_SIZE))
    out["clusters"], out["cluster_s"] = int(c.m), time.perf_counter() - t
    init = greedy_labels(c)
    for limit in (0, None):
        t = time.perf_counter()
        r = run_expansion(c, init, np.random.default_rng(seed), ExpansionOptions().max_sweeps, heal_limit=limit)
        e = r.energy
        out[f"coarse_heal_limit_{limit}"] = {
            "seconds": time.perf_counter() - t,
            "sweeps": r.sweeps,
            "hard_violations": e.hard_violations,
            "finite_energy": e.seam + e.label_cost,
        }
        print(json.dumps(out), flush=True)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--directions", type=int, default=100)
    ap.add_argument("--restarts", type=int, default=4)
    ap.add_argument("--meshes", nargs="*", default=["spot.obj", "stanford-bunny.obj"])
    ap.add_argument("--big", type=int, default=0)
    ap.add_argument("--big-directions", type=int, default=600)
    ap.add_argument("--coarse-only", action="store_true")
    a = ap.parse_args()
    res = {}
    if a.big and a.coarse_only:
        from bench_facesets import bunny_mesh

        V, F = bunny_mesh(a.big)
        print(json.dumps({"bunny_big_coarse": coarse_stages(V, F, a.big_directions)}, indent=1))
        return
    for name in a.meshes:
        m = load_mesh(os.path.join(HERE, "..", "tests", "data", name))
        res[name] = run(m.V_unit, m.F, a.directions, a.restarts, ["multilevel", "flat"])
        print(json.dumps({name: res[name]}), flush=True)
    if a.big:
        from bench_facesets import bunny_mesh

        V, F = bunny_mesh(a.big)
        res["bunny_big"] = run(V, F, a.big_directions, a.restarts, ["multilevel"])
        print(json.dumps({"bunny_big": res["bunny_big"]}), flush=True)
    print(json.dumps({"directions": a.directions, "restarts": a.restarts, "results": res}, indent=1))


if __name__ == "__main__":
    main()
