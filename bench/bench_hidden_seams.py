"""Hidden seams: mean ambient accessibility along the seams, plain seam length vs
accessibility-weighted (seam_cost="hidden"), on shared meshes. Prints JSON.

Usage: python bench/bench_hidden_seams.py [--directions 100] [--power 2]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from pipeline.meshio import load_mesh  # noqa: E402
from pipeline.params import JobParams  # noqa: E402
from pipeline.run import run_pipeline  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--directions", type=int, default=100)
    ap.add_argument("--power", type=float, default=2.0)
    ap.add_argument("--meshes", nargs="+", default=["spot.obj", "stanford-bunny.obj"])
    a = ap.parse_args()
    rows = []
    for name in a.meshes:
        mesh = load_mesh(os.path.join(HERE, "..", "tests", "data", name))
        row = {"mesh": name, "faces": int(len(mesh.F))}
        for cost in ("length", "hidden"):
            # "length" runs also compute accessibility (hidden_power 0 weights every edge by 1)
            p = JobParams(direction_budget=a.directions, restarts=2, seam_cost="hidden",
                          hidden_power=0.0 if cost == "length" else a.power)
            t = time.perf_counter()
            with tempfile.TemporaryDirectory() as d:
                r = run_pipeline(mesh, p, d, until="segment").report
            row[cost] = {
                "pieces": r["pieces"], "seam_length": r["seam_length"],
                "seam_accessibility": r["seam_accessibility"]["mean_along_seams"],
                "hard_violations": r["energy"]["hard_violations"], "seconds": time.perf_counter() - t,
            }
        row["surface_accessibility"] = r["seam_accessibility"]["mean_surface"]
        row["accessibility_change"] = row["hidden"]["seam_accessibility"] - row["length"]["seam_accessibility"]
        row["seam_length_change_fraction"] = row["hidden"]["seam_length"] / row["length"]["seam_length"] - 1
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(json.dumps({"power": a.power, "directions": a.directions, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
