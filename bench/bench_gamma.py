"""Table 1 of the paper on a shared mesh: for each gamma, segmentation residual
(Eq. 5 without label costs), pieces, ARAP residual, max deviation. Prints JSON
and writes bench/out/gamma.png.

Usage: python bench/bench_gamma.py [--mesh tests/data/stanford-bunny.obj] [--directions 100]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from deform.arap import ArapOptions  # noqa: E402
from deform.deformation import deform_segments  # noqa: E402
from pipeline.meshio import load_mesh  # noqa: E402
from segment.directions import DirectionOptions  # noqa: E402
from segment.energy import EnergyOptions  # noqa: E402
from segment.expansion import ExpansionOptions  # noqa: E402
from segment.facesets import FaceSetOptions, compute_face_sets  # noqa: E402
from segment.segments import segment_mesh  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default=os.path.join(os.path.dirname(__file__), "..", "tests", "data", "spot.obj"))
    ap.add_argument("--directions", type=int, default=100)
    ap.add_argument("--restarts", type=int, default=2)
    a = ap.parse_args()
    m = load_mesh(a.mesh)
    V, F = m.V_unit, m.F
    rows = []
    for gamma in (0.0, 0.001, 0.005, 0.01, 0.05, 0.1, 0.2):
        fs = compute_face_sets(V, F, FaceSetOptions(gamma=gamma, sampling=DirectionOptions(budget=a.directions)))
        seg = segment_mesh(V, F, fs, EnergyOptions(), ExpansionOptions(restarts=a.restarts))
        dfm = deform_segments(V, F, seg.segment_of_face, seg.segment_directions, ArapOptions())
        rows.append({
            "gamma": gamma,
            "face_sets": fs.n_labels,
            "segmentation_residual": seg.energy.seam,
            "hard_violations": seg.energy.hard_violations,
            "pieces": seg.n_segments,
            "arap_residual": float(sum(s.arap_residual for s in dfm.segments)),
            "max_deviation_fraction": float(max(s.max_displacement for s in dfm.segments)),
        })
        print(json.dumps(rows[-1]), flush=True)
    os.makedirs(os.path.join(os.path.dirname(__file__), "out"), exist_ok=True)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        g = [r["gamma"] for r in rows]
        fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
        ax[0].plot(g, [r["pieces"] for r in rows], "o-")
        ax[0].set_xlabel("gamma")
        ax[0].set_ylabel("pieces")
        ax[1].plot(g, [r["arap_residual"] for r in rows], "o-")
        ax[1].set_xlabel("gamma")
        ax[1].set_ylabel("ARAP residual")
        fig.tight_layout()
        name = os.path.splitext(os.path.basename(a.mesh))[0]
        fig.suptitle(f"{name}, {a.directions} directions")
        fig.tight_layout()
        fig.savefig(os.path.join(os.path.dirname(__file__), "out", f"gamma-{name}.png"), dpi=100)
    except ImportError:
        pass
    print(json.dumps({"mesh": os.path.basename(a.mesh), "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
