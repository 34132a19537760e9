"""Pieces too small to make, given to a neighbour where the verdict agrees
(issue 18; Sec. 5.1-5.2 charge a label once however many pieces it falls into).

The shell constraint (Eq. 4) can leave a piece of one or two triangles as a
buffer between two neighbours: giving it to either breaks a hard seam term
of the labeling's energy, which is measured on the input, before the
deformation, and with walls along the surface normal. Such a piece is a
needle a caster cannot make or handle. On the outputs the merge is often
harmless: the deformation and the contact walls' own directions let both
pieces slide apart. So each small piece joins the neighbour that shares its
longest boundary among those whose label holds all its faces, the result
is deformed, built and checked from its outputs (:mod:`mold.certify`), and
kept only when it fails no more checks than before and stays manufacturable
if it was.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from mold.assembly import Assembly
from pipeline.inputs import Inputs
from pipeline.meshio import CleanMesh
from pipeline.options import StageOptions
from pipeline.params import JobParams
from pipeline.stages import DeformationStage, Progress, SegmentationStage, run_certify, run_deformation, run_pieces
from segment.energy import SegmentationProblem
from segment.facesets import FaceSets
from segment.geometry import FaceGraph, face_normals_areas
from segment.segments import segmentation_of

#: A piece whose cavity area is below ``(SMALL_PIECE_SIDE * diagonal) ** 2`` is too
#: small to make (2% of the bounding-box diagonal: 2.3 mm on a 100 mm part).
SMALL_PIECE_SIDE = 0.02


@dataclass(frozen=True)
class SmallPieces:
    """The small pieces of a segmentation and where each would go.

    Attributes
    ----------
    segments : (k,) int64
        Small segments, smallest first.
    areas : (k,) float64
        Their areas, input units squared.
    targets : (k,) int64
        Label each would take (-1: no neighbour's label holds all its faces).
    """

    segments: np.ndarray
    areas: np.ndarray
    targets: np.ndarray

    def relabeled(self, labels: np.ndarray, segment_of_face: np.ndarray) -> np.ndarray:
        """(m,) int64: ``labels`` with every small segment that has a target moved to it."""
        out = labels.copy()
        for s, t in zip(self.segments, self.targets, strict=True):
            if t >= 0:
                out[segment_of_face == s] = t
        return out


def _holds(fs: FaceSets, label: int, faces: np.ndarray) -> bool:
    members = fs.faces_of(label)
    i = np.searchsorted(members, faces)
    return bool(np.all((i < len(members)) & (members[np.minimum(i, len(members) - 1)] == faces)))


def small_pieces(V: np.ndarray, F: np.ndarray, g: FaceGraph, fs: FaceSets, segment_of_face: np.ndarray,
                 seg_label: np.ndarray, side: float = SMALL_PIECE_SIDE) -> SmallPieces:
    """Segments smaller than ``(side * diagonal) ** 2`` and the label each could join.

    Parameters
    ----------
    V : (n, 3) float64
        Input vertices (any units; the threshold is relative to their diagonal).
    F : (m, 3) int64
    g : FaceGraph
        Dual graph of ``F``.
    fs : FaceSets
        The face sets the labeling was made from (indices into ``F``).
    segment_of_face : (m,) int64
    seg_label : (S,) int64
        Label of each segment.
    side : float
        Fraction of the bounding-box diagonal.

    Returns
    -------
    SmallPieces
    """
    _, A = face_normals_areas(V, F)
    S = len(seg_label)
    area = np.bincount(segment_of_face, weights=A, minlength=S)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    small = np.flatnonzero(area < (side * diag) ** 2)
    small = small[np.argsort(area[small], kind="stable")]
    a, b = segment_of_face[g.dual_i], segment_of_face[g.dual_j]
    seam = a != b
    a, b = a[seam], b[seam]
    targets = np.full(len(small), -1, dtype=np.int64)
    for k, s in enumerate(small):
        nb = np.r_[b[a == s], a[b == s]]
        faces = np.flatnonzero(segment_of_face == s)
        shared = np.bincount(nb, minlength=S)
        for o in np.argsort(-shared, kind="stable"):
            if shared[o] == 0:
                break
            if area[o] >= (side * diag) ** 2 and _holds(fs, int(seg_label[o]), faces):
                targets[k] = seg_label[o]
                break
    return SmallPieces(small.astype(np.int64), area[small], targets)


def merge_small_pieces(mesh: CleanMesh, fs: FaceSets, segs: SegmentationStage, dfm: DeformationStage,
                       asm: Assembly, opts: StageOptions, inputs: Inputs, params: JobParams,
                       progress: Progress) -> tuple[SegmentationStage, DeformationStage, Assembly, dict]:
    """Give the small pieces to their neighbours, deform and build again, and keep
    that only where the verdict on the outputs is no worse (module docstring).

    ``fs`` are the face sets before any round took memberships out; the
    returned dict is ``report.json``'s ``small_pieces`` (its ``found`` numbers
    the pieces as they were before the merge).
    """
    sg = segs.segmentation
    sp = small_pieces(mesh.V, mesh.F, segs.graph, fs, sg.segment_of_face, sg.seg_label)
    rep: dict = {"side_fraction": SMALL_PIECE_SIDE, "found": [
        {"piece": int(s), "area": float(a), "joins_label": int(t) if t >= 0 else None}
        for s, a, t in zip(sp.segments, sp.areas, sp.targets, strict=True)], "merged": 0}
    if not (sp.targets >= 0).any():
        return segs, dfm, asm, rep

    def p(stage: str, fraction: float, message: str) -> None:  # the removal rounds' stage is done
        progress("repair", 1.0, f"small pieces: {stage} {message}".rstrip())
    labels = sp.relabeled(sg.labels, sg.segment_of_face)
    ew = None
    if segs.accessibility is not None:  # hidden seams: the same edge weights as the labeling
        acc, g = segs.accessibility, segs.graph
        ew = (0.5 * (acc[g.dual_i] + acc[g.dual_j])) ** params.hidden_power
    problem = SegmentationProblem(mesh.V_unit, mesh.F, segs.graph, fs, opts.energy, no_seam=inputs.no_seam,
                                  edge_weight=ew)
    seg2 = segmentation_of(mesh.V_unit, mesh.F, problem, segs.graph, labels, sg.expansion, dict(sg.timings_s),
                           sg.merged_fragments)
    dfm2 = run_deformation(mesh, seg2, opts, inputs, p)
    if dfm2.tilts is not None and dfm2.tilts.tilted:  # the pieces are pulled along the tilted directions
        seg2 = replace(seg2, segment_directions=dfm2.tilts.directions)
    asm2 = run_pieces(mesh, seg2, dfm2, opts, params.wall_thickness, params.contact_width, p)
    before = run_certify(mesh, sg, dfm, asm, None, opts, inputs.max_deviation)
    after = run_certify(mesh, seg2, dfm2, asm2, None, opts, inputs.max_deviation)
    rep["checks_failed"] = {"before": len(before.reasons), "after": len(after.reasons)}
    if len(after.reasons) > len(before.reasons) or (before.manufacturable and not after.manufacturable):
        return segs, dfm, asm, rep
    rep["merged"] = int((sp.targets >= 0).sum())
    return replace(segs, segmentation=seg2), dfm2, asm2, rep
