"""Quality benchmark: is the result a mold a caster could use?

Runs the whole pipeline with default parameters on every mesh in
``../shared/meshes`` (or ``--meshes DIR``) and on generated shapes that stress
the same cases (a handle, thin limbs, several bodies), and reads the verdict
of each result (``report.json["verdict"]``, computed from the outputs by
``mold.certify``). Prints JSON: pieces, manufacturable, max deviation, height
fields, removable pieces, overlaps, cavity, failed checks and time per stage.
Writes one PNG per mesh into ``--out`` (default ``bench/out/quality``): the
input beside the cast, coloured by segment, from two views, with the sprue
(red) and vents (blue) drawn on the cast. Look at them.

The shared meshes come in arbitrary units (the bunny is 0.16 long); they are
scaled to ``--size`` mm along their longest side (default 100, a size a
caster pours; ``--size 0`` keeps their own) so that the sprue and vents,
sized in mm, fit them. The generated shapes are in mm already.

Usage: python bench/bench_quality.py [--only spot,cow] [--meshes DIR] [--out DIR] [--no-pictures]
       [--params JSON] [--size MM]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import trimesh

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

from pipeline.artifacts import segment_colors  # noqa: E402
from pipeline.meshio import clean_mesh, load_mesh  # noqa: E402
from pipeline.params import JobParams  # noqa: E402
from pipeline.run import run_pipeline  # noqa: E402


def generated() -> dict[str, trimesh.Trimesh]:
    """Shapes with a known difficulty, in millimetres."""
    torus = trimesh.creation.torus(major_radius=30.0, minor_radius=10.0, major_sections=64, minor_sections=24)
    body = trimesh.creation.icosphere(3, radius=20.0)
    limbs = [body]
    for axis in np.eye(3):
        for sign in (-1, 1):
            c = trimesh.creation.cylinder(radius=3.0, height=40.0, sections=24)
            c.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], axis))
            c.apply_translation(sign * axis * 35.0)
            limbs.append(c)
    # one solid, as a user would send it: the rods run into the sphere
    limbs = [trimesh.boolean.union(limbs, engine="manifold")]
    bodies = [trimesh.creation.icosphere(3, radius=10.0).apply_translation([x, 0, 0]) for x in (0.0, 30.0)]
    bodies.append(trimesh.creation.box(extents=[15.0, 15.0, 15.0]).apply_translation([0, 30, 0]))
    return {
        "handle (torus)": torus,
        "thin limbs (sphere with six rods)": trimesh.util.concatenate(limbs),
        "several bodies": trimesh.util.concatenate(bodies),
    }


def summary(rep: dict, seconds: float) -> dict:
    v = rep["verdict"]
    m = v.get("measured", {})
    hf = m.get("height_fields", {}).get("segments", [])
    pieces = m.get("pieces", {})
    removal = pieces.get("removal", {})
    checks: dict[str, int] = {}
    for r in v["reasons"]:
        checks[r["check"]] = checks.get(r["check"], 0) + 1
    cav = pieces.get("cavity")
    return {
        "faces": rep["input"]["triangles"],
        "pieces": rep["pieces"],
        "manufacturable": v["manufacturable"],
        "failed_checks": checks,
        "max_deviation_fraction": m.get("deviation", {}).get("max_deviation_fraction"),
        "height_fields": sum(1 for s in hf if s["back_facing"] == 0 and s["overlapping"] == 0),
        "segments": len(hf),
        "shell_violations": m.get("shell", {}).get("violating_edges"),
        "removable": len(removal.get("order", [])) if removal else None,
        "overlaps": len(pieces.get("overlaps", [])),
        "cavity_relative_difference": None if cav is None else cav["relative_difference"],
        "channels": _channels(rep.get("channels")),
        "fasteners": _fasteners(rep.get("fasteners")),
        "seconds": seconds,
        "timings_s": rep["timings_s"],
    }


def _fasteners(fs: dict | None) -> dict | None:
    if fs is None or not fs["made"]:
        return None if fs is None else {"skipped": fs["skipped"]}
    pairs = fs["pairs"]
    return {"flanges": len(fs["flanges"]), "bolts": sum(f["bolt_hole"] is not None for f in fs["flanges"]),
            "keys": len(fs["keys"]), "pairs": len(pairs), "pairs_with_two_keys": sum(p["keys"] >= 2 for p in pairs),
            "pairs_with_a_bolt": sum(p["bolts"] > 0 for p in pairs), "taken_back": len(fs["taken_back"])}


def _channels(ch: dict | None) -> dict | None:
    if ch is None:
        return None
    if not ch["cut"]:
        return {"skipped": ch["skipped"]}
    kinds = [c["kind"] for c in ch["channels"]]
    return {"sprues": kinds.count("sprue"), "vents": kinds.count("vent"), "vents_missing": len(ch["vents_missing"]),
            "split_pieces": len(ch["split_pieces"]), "pour_direction": ch["pour_direction"]}


def _exploded(fig, rows: int, res, colors, c, r) -> None:
    """Last row: the pieces as built (channels, flanges, pins and sockets cut),
    each moved out along its direction, from two sides; pins black, bolt
    holes orange."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    D = res.segmentation.segmentation.segment_directions
    fs = res.report.get("fasteners", {})
    for col, (elev, azim) in enumerate(((25, -60), (-25, 120))):
        ax = fig.add_subplot(rows, 2, 2 * (rows - 1) + col + 1, projection="3d")
        for k, s in enumerate(res.pieces.solids):
            V = s.V + D[k] * 0.6 * r
            N = trimesh.Trimesh(V, s.F, process=False).face_normals
            shade = 0.45 + 0.55 * np.clip(N @ np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]), 0, 1)
            ax.add_collection3d(Poly3DCollection(V[s.F], facecolors=colors[k] * shade[:, None], linewidths=0))
        for k in fs.get("keys", []):  # pins (black) where they stand on their piece
            p = np.asarray(k["start"]) + np.asarray(k["axis"]) * k["length"] / 2 + D[k["pin_piece"]] * 0.6 * r
            ax.scatter(*p, color="black", s=30, depthshade=False)
        for f in fs.get("flanges", []):  # bolt holes (orange), on the piece removed first
            if f["bolt_hole"] is not None:
                p = np.asarray(f["bolt_hole"]) + D[f["pieces"][0]] * 0.6 * r
                ax.scatter(*p, color="orange", s=30, depthshade=False)
        ax.set_xlim(c[0] - 1.6 * r, c[0] + 1.6 * r)
        ax.set_ylim(c[1] - 1.6 * r, c[1] + 1.6 * r)
        ax.set_zlim(c[2] - 1.6 * r, c[2] + 1.6 * r)
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
        ax.set_title(f"pieces, moved out: {len(fs.get('flanges', []))} flanges, {len(fs.get('keys', []))} keys")


def picture(path: str, name: str, mesh, res) -> None:
    """Input beside cast, coloured by segment, from the front and from above."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    seg = res.segmentation.segmentation
    colors = segment_colors(seg.n_segments) / 255.0
    surfaces = [("input", mesh.V, mesh.F, seg.segment_of_face)]
    if res.deformation is not None:
        d = res.deformation
        surfaces.append(("cast", d.V, d.F, d.deformation.segment_of_face))
    lo, hi = mesh.V.min(0), mesh.V.max(0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    rows = 3 if res.pieces is not None else 2
    fig = plt.figure(figsize=(10, 5 * rows))
    for row, (elev, azim) in enumerate(((10, -60), (80, -90))):
        for col, (label, V, F, s) in enumerate(surfaces):
            ax = fig.add_subplot(rows, 2, 2 * row + col + 1, projection="3d")
            N = trimesh.Trimesh(V, F, process=False).face_normals
            shade = 0.55 + 0.45 * np.clip(N @ np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]), 0, 1)
            ax.add_collection3d(Poly3DCollection(V[F], facecolors=colors[s] * shade[:, None], linewidths=0))
            ax.set_xlim(c[0] - r, c[0] + r)
            ax.set_ylim(c[1] - r, c[1] + r)
            ax.set_zlim(c[2] - r, c[2] + r)
            if label == "cast":
                for ch in res.report.get("channels", {}).get("channels", []):
                    a = np.asarray(ch["start"])
                    b = a + np.asarray(ch["axis"]) * ch["length"]
                    color = "red" if ch["kind"] == "sprue" else "blue"
                    ax.plot(*np.stack([a, b]).T, color=color, linewidth=3 if ch["kind"] == "sprue" else 1.5)
                    ax.scatter(*a, color=color, s=60 if ch["kind"] == "sprue" else 25, depthshade=False)
            ax.view_init(elev=elev, azim=azim)
            ax.set_axis_off()
            ax.set_title(f"{label} ({len(F)} faces)")
    if res.pieces is not None:
        _exploded(fig, rows, res, colors, c, r)
    v = res.report["verdict"]
    fig.suptitle(f"{name}: {res.report['pieces']} pieces, "
                 f"{'MANUFACTURABLE' if v['manufacturable'] else 'NOT MANUFACTURABLE'}")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--meshes", default=os.path.join(HERE, "..", "..", "shared", "meshes"))
    ap.add_argument("--out", default=os.path.join(HERE, "out", "quality"))
    ap.add_argument("--only", help="comma-separated names (file stems or generated names)")
    ap.add_argument("--no-pictures", action="store_true")
    ap.add_argument("--params", default="{}", help="job parameters as JSON (default: the defaults)")
    ap.add_argument("--size", type=float, default=100.0,
                    help="shared meshes: longest side in mm (target_size) unless --params sets it; 0: their own")
    a = ap.parse_args()
    params = JobParams(**json.loads(a.params))
    shared = params if (params.target_size is not None or not a.size) else params.model_copy(
        update={"target_size": a.size})
    os.makedirs(a.out, exist_ok=True)
    jobs = []
    if os.path.isdir(a.meshes):
        for f in sorted(os.listdir(a.meshes)):
            if f.endswith((".obj", ".ply", ".stl", ".off")):
                jobs.append((os.path.splitext(f)[0], lambda f=f: load_mesh(os.path.join(a.meshes, f)), shared))
    for name, tm in generated().items():
        jobs.append((name, lambda tm=tm: clean_mesh(np.asarray(tm.vertices), np.asarray(tm.faces, dtype=np.int64)),
                     params))
    only = set(a.only.split(",")) if a.only else None
    rows = {}
    for name, load, job_params in jobs:
        if only and name not in only and name.split(" ")[0] not in only:
            continue
        mesh = load()
        out = os.path.join(a.out, name.split(" ")[0])
        t = time.perf_counter()
        res = run_pipeline(mesh, job_params, out)
        rows[name] = summary(res.report, time.perf_counter() - t)
        if not a.no_pictures:
            picture(os.path.join(a.out, f"{name.split(' ')[0]}.png"), name, res.mesh, res)
        print(json.dumps({name: rows[name]}), file=sys.stderr)
    print(json.dumps({"bench": "quality", "params": json.loads(a.params) or "defaults", "shared_size_mm": a.size,
                      "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
