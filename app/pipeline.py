"""The library entry point shared by the CLI and the service.

``run_pipeline(mesh, params, out_dir, until=...)`` runs the stages in order
(face sets -> segmentation -> deformation -> mold pieces) on the unit-cube
mesh and writes every artifact in input units.
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np

from app.meshio import CleanMesh, write_json, write_ply
from app.params import JobParams
from segment.directions import DirectionOptions
from segment.energy import EnergyOptions
from segment.expansion import ExpansionOptions
from segment.facesets import FaceSetOptions, FaceSets, compute_face_sets
from segment.geometry import face_graph, face_normals_areas
from segment.segments import Segmentation, segment_mesh

Stage = Literal["facesets", "segment", "deform", "mold"]
STAGES: tuple[Stage, ...] = ("facesets", "segment", "deform", "mold")
Progress = Callable[[str, float, str], None]


def _noop(stage: str, fraction: float, message: str) -> None:
    return None


@dataclass
class PipelineResult:
    """What a run produced (arrays in unit-cube scale unless noted)."""

    mesh: CleanMesh
    facesets: FaceSets
    segmentation: Segmentation | None = None
    deformation: object | None = None
    mold: object | None = None
    report: dict = field(default_factory=dict)


def facesets_summary(fs: FaceSets, n_faces: int) -> dict:
    sizes = np.diff(fs.members_indptr)
    return {
        "directions_sampled": int(len(fs.sampled)),
        "face_sets": fs.n_labels,
        "faces": n_faces,
        "faces_per_set": {"min": int(sizes.min()), "median": float(np.median(sizes)), "max": int(sizes.max())},
        "marked_faces": int(fs.marked.sum()),
        "flipped_faces": int(fs.flipped.sum()),
        "timings_s": fs.timings_s,
    }


def segment_colors(n: int) -> np.ndarray:
    """(n, 3) uint8 distinct colours (golden-ratio hues)."""
    import colorsys

    return np.array(
        [[int(255 * c) for c in colorsys.hsv_to_rgb((0.13 + i * 0.618034) % 1.0, 0.65, 0.95)] for i in range(n)],
        dtype=np.uint8,
    ).reshape(-1, 3)


def labels_json(seg_of_face: np.ndarray, directions: np.ndarray, areas: np.ndarray, flipped: np.ndarray, occluded: np.ndarray) -> dict:
    S = len(directions)
    return {
        "segment_of_face": seg_of_face.astype(int).tolist(),
        "segments": [
            {
                "id": s,
                "direction": [float(x) for x in directions[s]],
                "faces": int((seg_of_face == s).sum()),
                "area": float(areas[s]),
                "flipped_faces": int(flipped[s]),
                "occluded_faces": int(occluded[s]),
            }
            for s in range(S)
        ],
    }


def sha256_file(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def run_pipeline(
    mesh: CleanMesh,
    params: JobParams,
    out_dir: str,
    until: Stage = "mold",
    progress: Progress = _noop,
) -> PipelineResult:
    """Run the pipeline up to stage ``until`` and write its artifacts.

    Parameters
    ----------
    mesh : CleanMesh
        Cleaned input (input units).
    params : JobParams
    out_dir : str
        Created if missing.
    until : {"facesets", "segment", "deform", "mold"}
    progress : callable
        ``progress(stage, fraction, message)``.

    Returns
    -------
    PipelineResult
    """
    os.makedirs(out_dir, exist_ok=True)
    timings: dict[str, float] = {}
    V, F = mesh.V_unit, mesh.F
    write_ply(os.path.join(out_dir, "mesh.ply"), mesh.V, F)

    t = time.perf_counter()
    fs = compute_face_sets(
        V,
        F,
        FaceSetOptions(
            gamma=params.gamma,
            min_set_area=params.min_set_area,
            directions=DirectionOptions(budget=params.directions, adaptive_fraction=params.adaptive_fraction),
            workers=params.workers,
        ),
        rng=np.random.default_rng(params.seed),
        progress=progress,
    )
    timings["facesets"] = time.perf_counter() - t
    result = PipelineResult(mesh=mesh, facesets=fs)
    report: dict = {
        "params": params.model_dump(),
        "input": mesh.summary(),
        "facesets": facesets_summary(fs, len(F)),
    }
    result.report = report
    if until == "facesets":
        np.savez_compressed(
            os.path.join(out_dir, "facesets.npz"),
            directions=fs.directions,
            members_indptr=fs.members_indptr,
            members=fs.members,
            marked=fs.marked,
        )
        write_json(os.path.join(out_dir, "facesets.json"), report["facesets"])
        report["timings_s"] = timings
        return result

    t = time.perf_counter()
    shell = "mold" if params.mode == "mold" else "mill"
    seg = segment_mesh(
        V,
        F,
        fs,
        EnergyOptions(label_cost=params.label_cost, shell=shell),
        ExpansionOptions(restarts=params.restarts, max_sweeps=params.max_sweeps, workers=params.workers, seed=params.seed),
        progress=progress,
    )
    timings["segment"] = time.perf_counter() - t
    result.segmentation = seg
    _, A = face_normals_areas(mesh.V, F)
    S = seg.n_segments
    seg_area = np.bincount(seg.segment_of_face, weights=A, minlength=S)
    occluded = seg.seg_marked - seg.seg_flipped
    write_json(
        os.path.join(out_dir, "labels.json"),
        labels_json(seg.segment_of_face, seg.seg_direction, seg_area, seg.seg_flipped, occluded),
    )
    write_ply(os.path.join(out_dir, "segments.ply"), mesh.V, F, segment_colors(S)[seg.segment_of_face])
    g = face_graph(F)
    seam = seg.segment_of_face[g.dual_i] != seg.segment_of_face[g.dual_j]
    E = g.edges[g.dual_edge[seam]]
    seam_len = float(np.linalg.norm(mesh.V[E[:, 1]] - mesh.V[E[:, 0]], axis=1).sum())
    v = seg.violations
    report["energy"] = {
        "total": seg.energy.total if seg.energy.hard_violations == 0 else None,
        "finite_part": seg.energy.seam + seg.energy.label_cost,
        "seam": seg.energy.seam,
        "label_cost": seg.energy.label_cost,
        "hard_violations": seg.energy.hard_violations,
    }
    report["violations"] = {
        "count": v.count,
        "seam_edges": [
            {"faces": [int(a), int(b)], "segments": [int(seg.segment_of_face[a]), int(seg.segment_of_face[b])],
             "midpoint": ((mesh.V[F[a]].mean(0) + mesh.V[F[b]].mean(0)) / 2).tolist()}
            for a, b in v.seam_faces[:1000]
        ],
        "unary_faces": v.unary_faces[:1000].tolist(),
    }
    report["seam_length"] = seam_len
    report["pieces"] = S
    report["expansion"] = {
        "restarts": [
            {"restart": r.restart, "hard_violations": r.energy.hard_violations,
             "energy": r.energy.seam + r.energy.label_cost, "sweeps": r.sweeps, "accepted_moves": r.accepted}
            for r in seg.expansion.runs
        ],
        "best_restart": seg.expansion.best.restart,
    }
    report["segments"] = labels_json(seg.segment_of_face, seg.seg_direction, seg_area, seg.seg_flipped, occluded)["segments"]
    if until != "segment":
        from app import stages

        stages.run_later_stages(result, params, out_dir, until, progress, timings)
    report["timings_s"] = timings
    write_json(os.path.join(out_dir, "report.json"), report)
    return result
