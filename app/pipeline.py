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
    no_deform: np.ndarray | None = None  # (m,) bool user region kept undeformed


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


def region_masks(mesh: CleanMesh, regions, kind: str) -> tuple[np.ndarray | None, list[tuple[str, np.ndarray]]]:
    """Resolve constraint regions (face indices, brush strokes) to one (m,) bool mask.

    Raises
    ------
    ValueError
        A face index out of range, or a region that selects no face.
    """
    from segment.constraints import Stroke, stroke_faces

    m = len(mesh.F)
    if not regions:
        return None, []
    total = np.zeros(m, dtype=bool)
    named = []
    for i, r in enumerate(regions):
        name = r.name or f"{kind}[{i}]"
        mask = np.zeros(m, dtype=bool)
        if r.faces:
            idx = np.asarray(r.faces, dtype=np.int64)
            bad = idx[(idx < 0) | (idx >= m)]
            if len(bad):
                raise ValueError(f"{kind} region {name}: face index {int(bad[0])} is out of range [0, {m - 1}]")
            mask[idx] = True
        for st in r.strokes:
            mask |= stroke_faces(mesh.V, mesh.F, Stroke(np.asarray(st.points, dtype=np.float64), st.radius, st.metric))
        if not mask.any():
            raise ValueError(f"{kind} region {name} selects no face (check its indices, stroke points and radius)")
        named.append((name, mask))
        total |= mask
    return total, named


def build_box(mesh: CleanMesh, params: JobParams):
    """The build box for face-set trimming, unit-cube units, or None.

    The piece's extra extent along its direction (mold wall, milled base) is
    taken off dz, and 2% off every side leaves room for the deformation.

    Raises
    ------
    ValueError
        A box too small for the wall or base alone.
    """
    if params.build_volume is None:
        return None
    from segment.buildvolume import BuildBox

    dx, dy, dz = params.build_volume
    if min(dx, dy, dz) <= 0:
        raise ValueError(f"build_volume sides must be positive, got {params.build_volume}")
    diag = float(np.linalg.norm(mesh.V.max(0) - mesh.V.min(0)))
    extra = {"mold": params.wall_thickness or 0.1 * diag, "mill": 0.05 * diag, "print": 0.0}[params.mode]
    if dz - extra <= 0.02 * dz:
        raise ValueError(
            f"build_volume dz = {dz:g} leaves no room for the piece: its {'wall' if params.mode == 'mold' else 'base'} "
            f"alone is {extra:g} ({params.unit}); give a larger dz or a thinner wall_thickness"
        )
    k = 0.98 / mesh.scale
    return BuildBox(dx * k, dy * k, (dz - extra) * k)


def load_previous(prev_dir: str, n_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """(segment_of_face, segment directions) from a previous run's labels.json.

    Raises
    ------
    ValueError
        Missing file or a labeling of a different mesh.
    """
    import json

    path = os.path.join(prev_dir, "labels.json")
    try:
        with open(path) as fh:
            lab = json.load(fh)
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot read the previous labeling {path}: {exc}") from None
    seg = np.asarray(lab["segment_of_face"], dtype=np.int64)
    if len(seg) != n_faces:
        raise ValueError(f"the previous labeling has {len(seg)} faces, this mesh {n_faces}: not the same mesh")
    D = np.asarray([s["direction"] for s in lab["segments"]], dtype=np.float64)
    return seg, D


def write_viewer(result: PipelineResult, params: JobParams, out_dir: str,
                 no_seam: np.ndarray | None, no_deform: np.ndarray | None) -> None:
    """The browser viewer's arrays (``viewer.bin`` / ``viewer.json``, see :mod:`app.viewerdata`)."""
    from app.viewerdata import write_viewer_data
    from mold.pieces import UNIT_TO_M

    mesh, seg, dfm = result.mesh, result.segmentation, result.deformation
    kw = {}
    if dfm is not None:
        kw = dict(V_deformed=mesh.to_input(dfm.V), F_deformed=dfm.F, segment_deformed=dfm.segment_of_face)
    write_viewer_data(out_dir, mesh.V, mesh.F, seg.segment_of_face, seg.seg_direction,
                      segment_colors(seg.n_segments), params.unit, UNIT_TO_M[params.unit],
                      no_seam=no_seam, no_deform=no_deform, **kw)


def run_pipeline(
    mesh: CleanMesh,
    params: JobParams,
    out_dir: str,
    until: Stage = "mold",
    progress: Progress = _noop,
    previous_dir: str | None = None,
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
    previous_dir : str, optional
        Output directory of an earlier run on the same mesh: segmentation
        starts from its labeling (more expansion moves under the new
        constraints, as the paper's interface does).

    Returns
    -------
    PipelineResult

    Raises
    ------
    ValueError
        Bad constraint regions or previous labeling (before any long work),
        and :class:`segment.constraints.InfeasibleConstraints` right after
        the face sets, before segmentation.
    """
    from segment.constraints import check_feasible, restrict_facesets

    timings: dict[str, float] = {}
    V, F = mesh.V_unit, mesh.F
    no_seam, seam_regions = region_masks(mesh, params.no_seam, "no_seam")
    no_deform, deform_regions = region_masks(mesh, params.no_deform, "no_deform")
    previous = load_previous(previous_dir, len(F)) if previous_dir else None
    box = build_box(mesh, params)
    os.makedirs(out_dir, exist_ok=True)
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
            kind="overhang" if params.mode == "print" else "height_field",
            overhang_angle=params.overhang_angle,
        ),
        rng=np.random.default_rng(params.seed),
        progress=progress,
    )
    if box is not None:
        from segment.buildvolume import trim_face_sets

        t2 = time.perf_counter()
        fs = trim_face_sets(V, F, fs, box)
        timings["build_volume"] = time.perf_counter() - t2
    timings["facesets"] = time.perf_counter() - t
    if no_deform is not None:
        fs = restrict_facesets(fs, no_deform)
    if no_seam is not None or no_deform is not None:
        check_feasible(fs, face_graph(F), len(F), no_seam, no_deform,
                       {"no_seam": seam_regions, "no_deform": deform_regions})
    result = PipelineResult(mesh=mesh, facesets=fs, no_deform=no_deform)
    report: dict = {
        "params": params.model_dump(),
        "input": mesh.summary(),
        "facesets": facesets_summary(fs, len(F)),
        "constraints": {
            "no_seam_faces": int(no_seam.sum()) if no_seam is not None else 0,
            "no_deform_faces": int(no_deform.sum()) if no_deform is not None else 0,
            "started_from_previous": previous_dir is not None,
        },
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
    g = face_graph(F)
    edge_weight = None
    acc = None
    if params.seam_cost == "hidden":
        from segment.ambient import accessibility

        progress("segment", 0.0, "ambient occlusion")
        acc = accessibility(V, F, params.ao_rays, np.random.default_rng(params.seed))
        edge_weight = (0.5 * (acc[g.dual_i] + acc[g.dual_j])) ** params.hidden_power
        timings["ambient_occlusion"] = time.perf_counter() - t
    shell = {"mold": "mold", "mill": "mill", "print": "print"}[params.mode]
    seg = segment_mesh(
        V,
        F,
        fs,
        EnergyOptions(label_cost=params.label_cost, shell=shell),
        ExpansionOptions(restarts=params.restarts, max_sweeps=params.max_sweeps, workers=params.workers, seed=params.seed),
        progress=progress,
        no_seam=no_seam,
        previous=previous,
        edge_weight=edge_weight,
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
    seam = seg.segment_of_face[g.dual_i] != seg.segment_of_face[g.dual_j]
    E = g.edges[g.dual_edge[seam]]
    seam_lengths = np.linalg.norm(mesh.V[E[:, 1]] - mesh.V[E[:, 0]], axis=1)
    seam_len = float(seam_lengths.sum())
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
    if acc is not None:
        ea = 0.5 * (acc[g.dual_i[seam]] + acc[g.dual_j[seam]])
        report["seam_accessibility"] = {
            "mean_along_seams": float((ea * seam_lengths).sum() / max(seam_len, 1e-300)),
            "mean_surface": float((acc * A).sum() / A.sum()),
        }
    report["pieces"] = S
    report["expansion"] = {
        "restarts": [
            {"restart": r.restart, "hard_violations": r.energy.hard_violations,
             "energy": r.energy.seam + r.energy.label_cost, "sweeps": r.sweeps, "accepted_moves": r.accepted,
             "refined": r.refined}
            for r in seg.expansion.runs
        ],
        "best_restart": seg.expansion.best.restart,
        "phases_s": seg.expansion.timings_s,
        "merged_fragments": seg.merged_fragments,
    }
    report["segments"] = labels_json(seg.segment_of_face, seg.seg_direction, seg_area, seg.seg_flipped, occluded)["segments"]
    if until != "segment":
        from app import stages

        stages.run_later_stages(result, params, out_dir, until, progress, timings)
    write_viewer(result, params, out_dir, no_seam, no_deform)
    report["timings_s"] = timings
    write_json(os.path.join(out_dir, "report.json"), report)
    return result
