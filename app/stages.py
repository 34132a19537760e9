"""Later pipeline stages (deformation, mold pieces) and their artifacts."""

from __future__ import annotations

import os
import time
from dataclasses import asdict

import numpy as np

from app.meshio import write_json, write_ply
from app.params import JobParams
from deform.arap import ArapOptions
from deform.deformation import deform_segments
from deform.deviation import hausdorff


def compact(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop unreferenced vertices, keeping order."""
    used = np.unique(F)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def run_later_stages(result, params: JobParams, out_dir: str, until: str, progress, timings: dict) -> None:
    from app.pipeline import labels_json
    from segment.geometry import face_normals_areas

    mesh, seg, report = result.mesh, result.segmentation, result.report
    if params.mode == "print":
        t = time.perf_counter()
        report["print"] = export_print_parts(result, params, out_dir, progress)
        timings["print"] = time.perf_counter() - t
        return
    t = time.perf_counter()
    dfm = deform_segments(
        mesh.V_unit,
        mesh.F,
        seg.segment_of_face,
        seg.seg_direction,
        ArapOptions(max_iter=params.arap_iterations, tol=params.arap_tol),
        progress=progress,
        fixed_faces=result.no_deform,
    )
    timings["deform"] = time.perf_counter() - t
    result.deformation = dfm
    Vd_in = mesh.to_input(dfm.V)
    Vc, Fc = compact(Vd_in, dfm.F)
    write_ply(os.path.join(out_dir, "deformed.ply"), Vc, Fc)
    N, A = face_normals_areas(Vc, Fc)
    S = seg.n_segments
    D = seg.seg_direction
    flipped = np.bincount(dfm.segment_of_face, weights=(np.einsum("ij,ij->i", N, D[dfm.segment_of_face]) < 0), minlength=S)
    write_json(
        os.path.join(out_dir, "deformed_labels.json"),
        labels_json(dfm.segment_of_face, D, np.bincount(dfm.segment_of_face, weights=A, minlength=S), flipped,
                    np.array([s.overlapping_after for s in dfm.segments])),
    )
    diag = float(np.linalg.norm(mesh.V.max(0) - mesh.V.min(0)))
    hd = hausdorff(mesh.V, mesh.F, Vc, Fc) / diag
    report["deformation"] = {
        "segments": [asdict(s) for s in dfm.segments],
        "hausdorff_fraction": hd,
        "failing_segments": dfm.failing_segments,
        "all_height_fields": not dfm.failing_segments,
    }
    if until == "deform":
        return
    from mold.pieces import build_and_export

    t = time.perf_counter()
    report["mold"] = build_and_export(result, params, out_dir, Vc, Fc, progress)
    timings["mold"] = time.perf_counter() - t


def export_print_parts(result, params: JobParams, out_dir: str, progress=None) -> dict:
    """Print mode (Sec. 8.5): close each segment with planar bases and export it.

    Writes ``print/part_NN.stl`` in the print frame (print direction +Z,
    minimum corner at the origin) and ``print/manifest.json``; returns the
    report section with each part's support area next to the best single
    orientation of the whole model. Each part is printed in the orientation
    (its segment direction or any of 600 others) that needs the least
    support; the support along the segment direction is reported too.
    """
    import trimesh

    from mold.pieces import machine_transform
    from mold.printparts import best_single_orientation, print_part
    from segment.directions import fibonacci_sphere

    mesh, seg = result.mesh, result.segmentation
    cos_hang = float(np.cos(np.radians(params.overhang_angle)))
    diag = float(np.linalg.norm(mesh.V.max(0) - mesh.V.min(0)))
    plate_tol = 1e-3 * diag
    os.makedirs(os.path.join(out_dir, "print"), exist_ok=True)
    parts, manifest = [], []
    dirs = np.concatenate([fibonacci_sphere(600, np.random.default_rng(params.seed)), seg.seg_direction])
    best_d, best_a = best_single_orientation(mesh.V, mesh.F, cos_hang, plate_tol, dirs)
    for s in range(seg.n_segments):
        d = seg.seg_direction[s]
        part = print_part(mesh.V, mesh.F[seg.segment_of_face == s], d, cos_hang, plate_tol)
        # a part prints on its own: also try every orientation and keep the least support
        pd, pa = best_single_orientation(part.V, part.F, cos_hang, plate_tol, np.concatenate([d[None], dirs]))
        T = machine_transform(pd, part.V)
        Vm = part.V @ T[:3, :3].T + T[:3, 3]
        name = f"print/part_{s:02d}.stl"
        trimesh.Trimesh(Vm, part.F, process=False).export(os.path.join(out_dir, name))
        row = {
            "id": s, "file": name, "segment_direction": d.tolist(), "print_direction": pd.tolist(),
            "transform": T.tolist(),
            "overhang_area": pa, "overhang_area_along_segment_direction": part.overhang_area,
            "watertight": part.watertight,
            "base_loops": part.base_loops, "fan_caps": part.fan_caps,
            "size": (Vm.max(0) - Vm.min(0)).tolist(),
        }
        manifest.append(row)
        parts.append(part)
        if progress is not None:
            progress("print", (s + 1) / seg.n_segments, f"part {s + 1}/{seg.n_segments}")
    out = {
        "overhang_angle_deg": params.overhang_angle,
        "units": f"{params.unit}^2",
        "parts": manifest,
        "total_overhang_area": float(sum(r["overhang_area"] for r in manifest)),
        "best_single_orientation": {"direction": best_d.tolist(), "overhang_area": best_a},
        "all_watertight": all(p.watertight for p in parts),
    }
    write_json(os.path.join(out_dir, "print", "manifest.json"), out)
    return out
