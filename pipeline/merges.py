"""Fewer mold pieces where the verdict on the outputs agrees (issue 18; Sec.
5.1-5.2 charge a label once however many pieces it falls into).

The labeling's hard seam terms (C2 marks, the shell constraint Eq. 4) are
measured on the input, before the deformation, and with walls along the
surface normal, so they forbid merges that the outputs allow: the
deformation turns marked faces into a height field and the contact walls'
own directions let the pieces slide apart. The shell constraint also
leaves pieces of one or two triangles as buffers between two neighbours,
needles a caster cannot make or handle. So, after the removal rounds:

1. every piece smaller than ``(SMALL_PIECE_SIDE * diagonal) ** 2`` joins the
   neighbour sharing its longest boundary whose label holds all its faces,
   all in one trial;
2. then one piece at a time joins a neighbour's label that holds all its
   faces (:func:`merge_candidates` orders them), within a trial budget.

Each trial is deformed, built and certified from its outputs
(:mod:`mold.certify`) and kept only when it fails no check more often than
the result so far and stays manufacturable if that was (:func:`no_worse`).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, replace

import numpy as np

from mold.assembly import Assembly
from mold.certify import Verdict, check_deviation, check_height_fields, check_shell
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


def _seam_pairs(g: FaceGraph, segment_of_face: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The segments on the two sides of every seam edge, (k,) int64 twice."""
    a, b = segment_of_face[g.dual_i], segment_of_face[g.dual_j]
    seam = a != b
    return a[seam], b[seam]


def small_pieces(V: np.ndarray, F: np.ndarray, g: FaceGraph, problem: SegmentationProblem,
                 segment_of_face: np.ndarray, seg_label: np.ndarray, side: float = SMALL_PIECE_SIDE) -> SmallPieces:
    """Segments smaller than ``(side * diagonal) ** 2`` and the label each could join.

    Parameters
    ----------
    V : (n, 3) float64
        Input vertices (any units; the threshold is relative to their diagonal).
    F : (m, 3) int64
    g : FaceGraph
        Dual graph of ``F``.
    problem : SegmentationProblem
        The labeling problem over ``F`` (its face sets say which label holds a face).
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
    a, b = _seam_pairs(g, segment_of_face)
    targets = np.full(len(small), -1, dtype=np.int64)
    for k, s in enumerate(small):
        nb = np.r_[b[a == s], a[b == s]]
        faces = np.flatnonzero(segment_of_face == s)
        shared = np.bincount(nb, minlength=S)
        for o in np.argsort(-shared, kind="stable"):
            if shared[o] == 0:
                break
            if area[o] >= (side * diag) ** 2 and problem.lookup(faces, np.full(len(faces), seg_label[o]))[0].all():
                targets[k] = seg_label[o]
                break
    return SmallPieces(small.astype(np.int64), area[small], targets)


#: Single merges tried after the small pieces, at most (each deforms the whole
#: result again, and builds and certifies it where the cast passes) ...
MAX_MERGE_TRIALS = 16
#: ... and at most this many faces over all of them (a 69k-face bunny: 11 trials).
MERGE_FACE_BUDGET = 800_000


@dataclass
class _Result:
    """One candidate result, built and certified."""

    segs: SegmentationStage
    dfm: DeformationStage
    asm: Assembly
    verdict: Verdict


def no_worse(before: Verdict, after: Verdict) -> bool:
    """Whether ``after`` fails no check more often than ``before`` (per kind of
    check) and is manufacturable if ``before`` is."""
    if before.manufacturable and not after.manufacturable:
        return False
    b, a = Counter(r.check for r in before.reasons), Counter(r.check for r in after.reasons)
    return all(a[k] <= b[k] for k in a)


def merge_candidates(problem: SegmentationProblem, g: FaceGraph, labels: np.ndarray, segment_of_face: np.ndarray,
                     seg_label: np.ndarray) -> list[tuple[int, int]]:
    """Every (segment, label) where a neighbouring segment's label holds all of the
    segment's faces, the fewest hard terms the move adds first (the energy's
    count on the input), then the fewest marked faces, then the longest shared
    boundary (dual edges).

    Returns
    -------
    list of (segment, label)
    """
    S = len(seg_label)
    a, b = _seam_pairs(g, segment_of_face)
    h0 = problem.energy(labels).hard_violations
    ranked = []
    for s in range(S):
        faces = np.flatnonzero(segment_of_face == s)
        shared = np.bincount(np.r_[b[a == s], a[b == s]], minlength=S)
        for lab in np.unique(seg_label[np.flatnonzero(shared)]):
            member, marked = problem.lookup(faces, np.full(len(faces), lab))
            if not member.all():
                continue
            trial = labels.copy()
            trial[faces] = lab
            added = problem.energy(trial).hard_violations - h0
            ranked.append((added, int(marked.sum()), -int(shared[seg_label == lab].sum()), s, int(lab)))
    ranked.sort()
    return [(r[3], r[4]) for r in ranked]


def merge_pieces(mesh: CleanMesh, fs: FaceSets, segs: SegmentationStage, dfm: DeformationStage,
                 asm: Assembly, opts: StageOptions, inputs: Inputs, params: JobParams,
                 progress: Progress) -> tuple[SegmentationStage, DeformationStage, Assembly, dict]:
    """Fewer pieces where the verdict on the outputs agrees (module docstring).

    First every small piece joins its neighbour, all in one trial; then single
    pieces join a neighbour's label one trial at a time, in the order of
    :func:`merge_candidates`, each kept when :func:`no_worse` than the result
    so far (at most :data:`MAX_MERGE_TRIALS` trials and
    :data:`MERGE_FACE_BUDGET` faces over them).

    ``fs`` are the face sets before any round took memberships out; the
    returned dict is ``report.json``'s ``piece_merges`` (pieces numbered as
    they were when each trial started).
    """
    sg = segs.segmentation
    problem = _problem(mesh, fs, segs, opts, inputs, params)
    cur = _Result(segs, dfm, asm, run_certify(mesh, sg, dfm, asm, None, opts, inputs.max_deviation))
    sp = small_pieces(mesh.V, mesh.F, segs.graph, problem, sg.segment_of_face, sg.seg_label)
    budget = min(MAX_MERGE_TRIALS, MERGE_FACE_BUDGET // max(len(mesh.F), 1))
    rep: dict = {"small_side_fraction": SMALL_PIECE_SIDE, "small": [
        {"piece": int(s), "area": float(a), "joins_label": int(t) if t >= 0 else None}
        for s, a, t in zip(sp.segments, sp.areas, sp.targets, strict=True)],
        "pieces_before": sg.n_segments, "trial_budget": budget, "trials": []}
    if (sp.targets >= 0).any():
        cur = _try(cur, sp.relabeled(sg.labels, sg.segment_of_face), [int(x) for x in sp.segments[sp.targets >= 0]],
                   -1, mesh, problem, opts, inputs, params, progress, rep)
    refused: set[tuple[int, int]] = set()  # (first face of the segment, label)
    for _ in range(budget):
        sg = cur.segs.segmentation
        first = np.full(sg.n_segments, len(mesh.F))
        np.minimum.at(first, sg.segment_of_face, np.arange(len(mesh.F)))
        todo = [(s, lab) for s, lab in merge_candidates(problem, cur.segs.graph, sg.labels, sg.segment_of_face,
                                                        sg.seg_label) if (int(first[s]), lab) not in refused]
        if not todo:
            break
        s, lab = todo[0]
        labels = sg.labels.copy()
        labels[sg.segment_of_face == s] = lab
        before = cur
        cur = _try(cur, labels, [s], lab, mesh, problem, opts, inputs, params, progress, rep)
        if cur is before:
            refused.add((int(first[s]), lab))
    rep["pieces_after"] = cur.segs.segmentation.n_segments
    rep["merged"] = rep["pieces_before"] - rep["pieces_after"]
    return cur.segs, cur.dfm, cur.asm, rep


def _problem(mesh: CleanMesh, fs: FaceSets, segs: SegmentationStage, opts: StageOptions, inputs: Inputs,
             params: JobParams) -> SegmentationProblem:
    """The labeling problem the segmentation was made under (the face sets before the rounds)."""
    ew = None
    if segs.accessibility is not None:  # hidden seams: the same edge weights as the labeling
        acc, g = segs.accessibility, segs.graph
        ew = (0.5 * (acc[g.dual_i] + acc[g.dual_j])) ** params.hidden_power
    return SegmentationProblem(mesh.V_unit, mesh.F, segs.graph, fs, opts.energy, no_seam=inputs.no_seam,
                               edge_weight=ew)


def _try(cur: _Result, labels: np.ndarray, pieces: list[int], label: int, mesh: CleanMesh,
         problem: SegmentationProblem, opts: StageOptions, inputs: Inputs, params: JobParams, progress: Progress,
         rep: dict) -> _Result:
    """Deform, build and certify ``labels``; the new result where it is no worse, else ``cur``."""
    k = len(rep["trials"]) + 1

    def p(stage: str, fraction: float, message: str) -> None:  # the removal rounds' stage is done
        progress("repair", 1.0, f"merge {k}: {stage} {message}".rstrip())
    sg = cur.segs.segmentation
    seg2 = segmentation_of(mesh.V_unit, mesh.F, problem, cur.segs.graph, labels, sg.expansion, dict(sg.timings_s),
                           sg.merged_fragments)
    dfm2 = run_deformation(mesh, seg2, opts, inputs, p)
    if dfm2.tilts is not None and dfm2.tilts.tilted:  # the pieces are pulled along the tilted directions
        seg2 = replace(seg2, segment_directions=dfm2.tilts.directions)
    verdict = _surface_verdict(dfm2, seg2.segment_directions, inputs.max_deviation)
    kept = no_worse(cur.verdict, verdict)  # the cast's own checks first: they cost no pieces
    if kept:
        asm2 = run_pieces(mesh, seg2, dfm2, opts, params.wall_thickness, params.contact_width, p)
        verdict = run_certify(mesh, seg2, dfm2, asm2, None, opts, inputs.max_deviation)
        kept = no_worse(cur.verdict, verdict)
    rep["trials"].append({"pieces": pieces, "label": None if label < 0 else label, "kept": kept,
                          "failed_checks": dict(Counter(r.check for r in verdict.reasons))})
    return _Result(replace(cur.segs, segmentation=seg2), dfm2, asm2, verdict) if kept else cur


def _surface_verdict(dfm: DeformationStage, directions: np.ndarray, max_deviation: float) -> Verdict:
    """The checks of the cast alone (C1, C2, the shell constraint, the deviation):
    part of :func:`mold.certify.certify`, without the pieces."""
    reasons = check_height_fields(dfm.V, dfm.F, dfm.deformation.segment_of_face, directions)[0]
    reasons += check_shell(dfm.V, dfm.F, dfm.deformation.segment_of_face, directions)[0]
    reasons += check_deviation(dfm.deviation, max_deviation)[0]
    return Verdict(not reasons, reasons, {})
