"""Segments: connected components of equally labelled faces (Sec. 3, Eq. 1; Sec. 5).

Each segment becomes one piece with its label's direction.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from segment.bodies import GROUP_FACES, by_body_result, mesh_bodies, minimize_by_body
from segment.energy import (
    Energy,
    EnergyOptions,
    SegmentationProblem,
    Violations,
    check_labeling,
)
from segment.expansion import ExpansionOptions, ExpansionResult, minimize
from segment.facesets import FaceSets
from segment.geometry import (
    FaceGraph,
    connected_components,
    face_graph,
    face_normals_areas,
)


@dataclass(frozen=True)
class Segmentation:
    """Result of the labeling stage.

    Attributes
    ----------
    labels : (m,) int64
        Face-set label per face.
    segment_of_face : (m,) int64
        Segment id per face, 0..S-1, segments ordered by decreasing area.
    seg_label : (S,) int64
        Label of each segment.
    segment_directions : (S, 3) float64
        Unit fabrication direction of each segment.
    seg_flipped : (S,) int64
        Faces of the segment flipped for its direction (d . n < 0).
    seg_marked : (S,) int64
        Faces marked (flipped or occluded) in the segment's face set.
    energy : Energy
        Of ``labels``, recomputed from scratch.
    violations : Violations
        Every hard-constraint violation left, by location.
    expansion : ExpansionResult
    merged_fragments : int
        Small pieces given to a neighbouring label after the optimizer
        (:func:`merge_fragments`).
    """

    labels: np.ndarray
    segment_of_face: np.ndarray
    seg_label: np.ndarray
    segment_directions: np.ndarray
    seg_flipped: np.ndarray
    seg_marked: np.ndarray
    energy: Energy
    violations: Violations
    expansion: ExpansionResult
    timings_s: dict
    merged_fragments: int = 0

    @property
    def n_segments(self) -> int:
        return len(self.seg_label)


def segments_from_labels(
    F: np.ndarray | None, g: FaceGraph, labels: np.ndarray, A: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Connected components of equal labels, numbered by decreasing area.

    Parameters
    ----------
    F : (m, 3) int64 or None
        Only its length is used (None: ``len(labels)``).
    g : FaceGraph
    labels : (m,) int64
    A : (m,) float64
        Face areas (for ordering).

    Returns
    -------
    segment_of_face : (m,) int64
    seg_label : (S,) int64
    """
    same = labels[g.dual_i] == labels[g.dual_j]
    n, comp = connected_components(len(labels), g.dual_i[same], g.dual_j[same])
    area = np.bincount(comp, weights=A, minlength=n)
    order = np.argsort(-area, kind="stable")
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    seg = rank[comp]
    seg_label = np.zeros(n, dtype=np.int64)
    seg_label[seg] = labels
    return seg, seg_label


def merge_fragments(
    problem: SegmentationProblem,
    g: FaceGraph,
    labels: np.ndarray,
    A: np.ndarray,
    max_merges: int = 10_000,
    tolerate_area: float = 0.0,
) -> tuple[np.ndarray, int]:
    """Give small pieces to a neighbouring piece's label where that is allowed.

    A label may fall apart into several connected pieces, each of which is a
    separate part to make, while the energy charges the label once. Smallest
    pieces first, each piece is relabeled to the label of an adjacent piece
    (the one sharing the longest boundary first) when every one of its faces
    may take that label, hard violations do not increase and the finite
    energy rises by less than half a label cost (the price of a piece).

    With ``tolerate_area > 0`` (print mode, where a face outside its label's
    set only needs support, Eq. 17) a piece of at most that area may also
    take a label that does not hold all its faces; its seam hard terms must
    still not increase. Such faces are then counted as violations (support
    needed), never hidden.

    Returns
    -------
    labels : (m,) int64
    merges : int
    """
    labels = labels.copy()
    lam = problem.options.label_cost
    en = problem.energy(labels)
    merges = 0
    outside = _non_members(problem, labels) if tolerate_area > 0 else 0
    while merges < max_merges:
        seg, seg_label = segments_from_labels(None, g, labels, A)
        S = len(seg_label)
        if S <= 1:
            break
        area = np.bincount(seg, weights=A, minlength=S)
        diff = seg[g.dual_i] != seg[g.dual_j]
        si, sj = seg[g.dual_i[diff]], seg[g.dual_j[diff]]
        ln = problem.length[np.flatnonzero(diff)]
        done = False
        for c in np.argsort(area, kind="stable"):
            faces = np.flatnonzero(seg == c)
            nb = np.r_[sj[si == c], si[sj == c]]
            w = np.r_[ln[si == c], ln[sj == c]]
            if len(nb) == 0:
                continue
            shared = np.bincount(nb, weights=w, minlength=S)
            for o in np.argsort(-shared):
                if shared[o] <= 0:
                    break
                lab = int(seg_label[o])
                member, _ = problem.lookup(faces, np.full(len(faces), lab))
                tolerated = area[c] <= tolerate_area
                if not member.all() and not tolerated:
                    continue
                trial = labels.copy()
                trial[faces] = lab
                e2 = problem.energy(trial)
                h_new, h_old = e2.hard_violations, en.hard_violations
                trial_outside = _non_members(problem, trial) if tolerated else outside
                if tolerated:  # compare seam terms only
                    h_new -= trial_outside
                    h_old -= outside
                if h_new <= h_old and (e2.seam + e2.label_cost) < (en.seam + en.label_cost) + 0.5 * lam:
                    labels, en, outside = trial, e2, trial_outside
                    merges += 1
                    done = True
                    break
            if done:
                break
        if not done:
            break
    return labels, merges


def _non_members(problem: SegmentationProblem, labels: np.ndarray) -> int:
    member, _ = problem.lookup(np.arange(problem.m), labels)
    return int((~member).sum())


def segment_mesh(
    V: np.ndarray,
    F: np.ndarray,
    facesets: FaceSets,
    energy: EnergyOptions = EnergyOptions(),
    expansion: ExpansionOptions = ExpansionOptions(),
    progress: Callable[[str, float, str], None] | None = None,
    labels0: np.ndarray | None = None,
    no_seam: np.ndarray | None = None,
    previous: tuple[np.ndarray, np.ndarray] | None = None,
    merge_area: float = 0.01,
    edge_weight: np.ndarray | None = None,
    graph: FaceGraph | None = None,
) -> Segmentation:
    """Label faces by alpha-expansion and split labels into segments.

    Parameters
    ----------
    V : (n, 3) float64
        Unit-cube vertices.
    F : (m, 3) int64
    facesets : FaceSets
    energy, expansion : options
    progress : callable, optional
    labels0 : (m,) int64, optional
        Start from this labeling.
    no_seam : (m,) bool, optional
        Faces no seam may touch (Sec. 5.3). No-deformation faces are handled
        by restricting ``facesets`` first (:func:`segment.constraints.restrict_facesets`).
    edge_weight : (e,) float64, optional
        Factor on each dual edge's seam cost (hidden seams, :mod:`segment.ambient`).
    graph : FaceGraph, optional
        ``face_graph(F)``, when the caller has it.
    merge_area : float
        Print mode: pieces up to this fraction of the total area may join a
        neighbouring label that does not hold all their faces (default 0.01).
    previous : (seg_of_face (m,) int64, segment_directions (S, 3) float64), optional
        A previous run's segments: the start labeling maps each face to its
        label closest to the previous direction (face sets may differ).

    Returns
    -------
    Segmentation
    """
    t0 = time.perf_counter()
    g = face_graph(F) if graph is None else graph
    bodies = mesh_bodies(g, len(F), facesets, GROUP_FACES)
    problem: SegmentationProblem | None = None
    if previous is not None and labels0 is None:
        from segment.constraints import labels_from_previous

        problem = SegmentationProblem(V, F, g, facesets, energy, no_seam=no_seam, edge_weight=edge_weight)
        labels0 = labels_from_previous(problem, *previous)
    if bodies.count > 1:  # each body on its own (segment.bodies); the whole problem after
        problem = None
        t1 = time.perf_counter()
        runs = minimize_by_body(V, F, g, facesets, bodies, energy, expansion, progress, labels0, no_seam,
                                edge_weight)
        problem = SegmentationProblem(V, F, g, facesets, energy, no_seam=no_seam, edge_weight=edge_weight)
        res = by_body_result(problem, runs)
    else:
        if problem is None:
            problem = SegmentationProblem(V, F, g, facesets, energy, no_seam=no_seam, edge_weight=edge_weight)
        t1 = time.perf_counter()
        res = minimize(problem, expansion, progress, labels0)
    t2 = time.perf_counter()
    _, A = face_normals_areas(V, F)
    tol = merge_area if energy.kind == "overhang" else 0.0
    labels, merges = merge_fragments(problem, g, res.best.labels, A, tolerate_area=tol * float(A.sum()))
    timings = {"problem": t1 - t0, "expansion": t2 - t1, "merge": time.perf_counter() - t2}
    return segmentation_of(V, F, problem, g, labels, res, timings, merges)


def segmentation_of(V: np.ndarray, F: np.ndarray, problem: SegmentationProblem, g: FaceGraph, labels: np.ndarray,
                    res: ExpansionResult, timings_s: dict, merged_fragments: int = 0) -> Segmentation:
    """The segments of a labeling, with their directions, marks and energy.

    Parameters
    ----------
    V : (n, 3) float64
        Unit-cube vertices.
    F : (m, 3) int64
    problem : SegmentationProblem
        The labeling problem over ``V``, ``F``.
    g : FaceGraph
    labels : (m,) int64
        Label of each face (every face a member of its label's set).
    res : ExpansionResult
        The optimizer's record that led to ``labels``.
    timings_s : dict
        Seconds so far; ``merge`` (this call) is added.
    merged_fragments : int
    """
    t2 = time.perf_counter()
    facesets = problem.facesets
    N, A = face_normals_areas(V, F)
    seg, seg_label = segments_from_labels(F, g, labels, A)
    S = len(seg_label)
    D = facesets.label_directions[seg_label]
    flipped = (np.einsum("ij,ij->i", N, D[seg]) < 0).astype(np.int64)
    _, mk = problem.lookup(np.arange(len(F)), labels)
    return Segmentation(
        labels=labels,
        segment_of_face=seg,
        seg_label=seg_label,
        segment_directions=D,
        seg_flipped=np.bincount(seg, weights=flipped, minlength=S).astype(np.int64),
        seg_marked=np.bincount(seg, weights=mk.astype(np.int64), minlength=S).astype(np.int64),
        energy=problem.energy(labels),
        violations=check_labeling(problem, labels),
        expansion=res,
        timings_s={**timings_s, "merge": timings_s.get("merge", 0.0) + time.perf_counter() - t2},
        merged_fragments=merged_fragments,
    )
