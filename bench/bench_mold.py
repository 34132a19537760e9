"""Mold pieces with shared contact walls vs bare sweeps, on shared meshes. Prints JSON.

Per mesh: the pipeline runs once (segmentation and deformation), then the mold
pieces are built from its deformed surface both ways (bare sweeps along each
direction, Sec. 8.1 read literally; and with the contact walls of
``mold.pieces.contact_walls`` at the width the pipeline chose) and compared:
pieces valid, pairwise overlap volume (fraction of diag^3), removable pieces,
enclosed cavity vs cast volume (closed meshes), build time.

Usage: python bench/bench_mold.py [--directions 60] [--meshes spot.obj cow.obj ...]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from mold.pieces import (  # noqa: E402
    Solid,
    cavity_check,
    contact_walls,
    removal_analysis,
    signed_volume,
    solid_checks,
    sweep_solid,
    to_manifold,
)
from pipeline.meshio import load_mesh  # noqa: E402
from pipeline.params import JobParams  # noqa: E402
from pipeline.run import run_pipeline  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def evaluate(V, F, D, solids, closed, diag):
    t = time.perf_counter()
    man = [to_manifold(s) for s in solids]
    S = len(solids)
    ov = sum(max((man[i] ^ man[j]).volume(), 0.0) for i in range(S) for j in range(i + 1, S))
    rem = removal_analysis(solids, D, Solid(V, F), eps=1e-4 * diag)
    cav = cavity_check(man, signed_volume(V, F)) if closed else None
    return {
        "valid": sum(c["watertight"] and c["volume"] > 0 for c in map(solid_checks, solids)),
        "overlap_fraction_of_diag3": ov / diag**3,
        "removable": sum(r["removable"] for r in rem),
        "cavity_relative_difference": None if cav is None else cav["relative_difference"],
        "check_s": time.perf_counter() - t,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--directions", type=int, default=60)
    ap.add_argument("--meshes", nargs="+", default=["spot.obj", "cow.obj", "fandisk.obj", "stanford-bunny.obj"])
    a = ap.parse_args()
    rows = []
    for name in a.meshes:
        mesh = load_mesh(os.path.join(HERE, "..", "tests", "data", name))
        with tempfile.TemporaryDirectory() as d:
            t = time.perf_counter()
            res = run_pipeline(mesh, JobParams(direction_budget=a.directions, restarts=2), d)
            total = time.perf_counter() - t
            rep = res.report
        dfm, seg = res.deformation.deformation, res.segmentation.segmentation
        used = np.unique(dfm.F)
        remap = np.full(len(dfm.V), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        V, F = mesh.to_input(dfm.V)[used], remap[dfm.F]
        D, S = seg.segment_directions, seg.n_segments
        diag = float(np.linalg.norm(V.max(0) - V.min(0)))
        wall = 0.1 * diag
        width = rep["mold"]["contact_walls"]["width"]
        t = time.perf_counter()
        bare = [sweep_solid(V, F[dfm.segment_of_face == s], D[s], wall) for s in range(S)]
        tb = time.perf_counter() - t
        t = time.perf_counter()
        cw = contact_walls(V, F, dfm.segment_of_face, D, width)
        walled = [sweep_solid(cw.patch_V[s], cw.patch_faces[s], D[s], wall) for s in range(S)]
        tw = time.perf_counter() - t
        row = {
            "mesh": name,
            "faces": int(len(mesh.F)),
            "pieces": S,
            "closed": bool(mesh.watertight),
            "hard_violations": rep["energy"]["hard_violations"],
            "contact_width_fraction_of_diag": width / diag,
            "widths_tried": rep["mold"]["contact_walls"]["tried"],
            "blocking_wall_edges": int(cw.blocking_edges.sum()),
            "line_contact_edges": int(cw.line_edges.sum()),
            "seam_edges": cw.seam_edges,
            "bare": {**evaluate(V, F, D, bare, mesh.watertight, diag), "build_s": tb},
            "walls": {**evaluate(V, F, D, walled, mesh.watertight, diag), "build_s": tw},
            "pipeline_s": total,
            "mold_stage_s": rep["timings_s"]["mold"],
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(json.dumps({"bench": "mold", "directions": a.directions, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
