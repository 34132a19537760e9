"""Job inputs resolved before any long work: constraint regions (Sec. 5.3),
the build box (Sec. 4.2) and an earlier run's labeling.

Each function validates what the user gave and raises ``ValueError`` with a
message naming what was expected, so that a bad job fails in seconds.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

import numpy as np

from pipeline.fabrication import Fabrication
from pipeline.meshio import CleanMesh
from pipeline.params import JobParams, Region
from segment.buildvolume import BuildBox
from segment.constraints import Stroke, stroke_faces


@dataclass(frozen=True)
class Inputs:
    """What a job's constraints and options resolve to on its mesh.

    Attributes
    ----------
    no_seam : (m,) bool or None
        Faces no seam may touch (union of the no-seam regions).
    seam_regions : list of (str, (m,) bool)
        Each named no-seam region, for error messages.
    no_deform : (m,) bool or None
        Faces kept undeformed.
    deform_regions : list of (str, (m,) bool)
    previous : ((m,) int64, (S, 3) float64) or None
        An earlier run's segment of each face and segment directions.
    box : BuildBox or None
        The build box for face-set trimming, unit-cube units.
    max_deviation : float
        Deviation tolerance between input and cast, input units.
    """

    no_seam: np.ndarray | None
    seam_regions: list
    no_deform: np.ndarray | None
    deform_regions: list
    previous: tuple[np.ndarray, np.ndarray] | None
    box: BuildBox | None
    max_deviation: float


def region_masks(
    mesh: CleanMesh, regions: list[Region], kind: str
) -> tuple[np.ndarray | None, list[tuple[str, np.ndarray]]]:
    """Resolve constraint regions (face indices, brush strokes) to one (m,) bool mask.

    Raises
    ------
    ValueError
        A face index out of range, or a region that selects no face.
    """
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


def build_box(mesh: CleanMesh, params: JobParams, fab: Fabrication) -> BuildBox | None:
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
    dx, dy, dz = params.build_volume
    if min(dx, dy, dz) <= 0:
        raise ValueError(f"build_volume sides must be positive, got {params.build_volume}")
    diag = float(np.linalg.norm(mesh.V.max(0) - mesh.V.min(0)))
    extra = fab.extent(params.wall_thickness, diag)
    if dz - extra <= 0.02 * dz:
        raise ValueError(
            f"build_volume dz = {dz:g} leaves no room for the piece: its {'wall' if fab.pieces == 'mold' else 'base'} "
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


def resolve_inputs(mesh: CleanMesh, params: JobParams, fab: Fabrication, previous_dir: str | None) -> Inputs:
    """Resolve and validate every input of a job (see :class:`Inputs`).

    Raises
    ------
    ValueError
        A bad region, length, build box or previous labeling.
    """
    params.check_lengths(float(np.linalg.norm(mesh.V.max(0) - mesh.V.min(0))))
    no_seam, seam_regions = region_masks(mesh, params.no_seam, "no_seam")
    no_deform, deform_regions = region_masks(mesh, params.no_deform, "no_deform")
    previous = load_previous(previous_dir, len(mesh.F)) if previous_dir else None
    box = build_box(mesh, params, fab)
    return Inputs(no_seam, seam_regions, no_deform, deform_regions, previous, box, deviation_tolerance(mesh, params))


#: Longest sides (mm) outside this range are reported as implausible for a cast.
PLAUSIBLE_SIZE_MM = (10.0, 3000.0)


def size_warnings(mesh: CleanMesh, unit: str) -> list[str]:
    """Warnings when the mesh's size looks wrong for its unit (a model in metres read as mm)."""
    from pipeline.params import UNIT_TO_M

    side = float(np.ptp(mesh.V, axis=0).max())
    mm = side * UNIT_TO_M[unit] * 1000.0
    lo, hi = PLAUSIBLE_SIZE_MM
    if lo <= mm <= hi:
        return []
    in_mm = "" if unit == "mm" else f" ({mm:.4g} mm)"
    return [f"the cast's longest side is {side:.4g} {unit}{in_mm}, {'smaller' if mm < lo else 'larger'} "
            f"than a cast usually is ({lo:g} to {hi:g} mm): if the file was modelled in another unit, set unit "
            f"(mm, cm, m, in) or target_size (--unit, --size)"]


#: Default deviation tolerance, as a fraction of the bbox diagonal.
DEFAULT_DEVIATION = 0.01
#: Share of the deviation tolerance that relaxation may ask of the deformation
#: (:attr:`segment.facesets.FaceSetOptions.max_depth`); the rest is left for
#: ARAP spreading the correction over the neighbourhood.
RELAX_DEPTH_SHARE = 1.0


def deviation_tolerance(mesh: CleanMesh, params: JobParams) -> float:
    """The job's deviation tolerance in input units.

    (:meth:`JobParams.check_lengths` refused one larger than the diagonal.)
    """
    diag = float(np.linalg.norm(mesh.V.max(0) - mesh.V.min(0)))
    return DEFAULT_DEVIATION * diag if params.max_deviation is None else float(params.max_deviation)
