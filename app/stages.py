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
