"""Segments: connected components of equally labelled faces (Sec. 3, Eq. 1; Sec. 5).

Each segment becomes one piece with its label's direction.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from segment.energy import Energy, EnergyOptions, SegmentationProblem, Violations, check_labeling
from segment.expansion import ExpansionOptions, ExpansionResult, minimize
from segment.facesets import FaceSets
from segment.geometry import FaceGraph, connected_components, face_graph, face_normals_areas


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
    seg_direction : (S, 3) float64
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
    """

    labels: np.ndarray
    segment_of_face: np.ndarray
    seg_label: np.ndarray
    seg_direction: np.ndarray
    seg_flipped: np.ndarray
    seg_marked: np.ndarray
    energy: Energy
    violations: Violations
    expansion: ExpansionResult
    timings_s: dict

    @property
    def n_segments(self) -> int:
        return int(len(self.seg_label))


def segments_from_labels(F: np.ndarray, g: FaceGraph, labels: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Connected components of equal labels, numbered by decreasing area.

    Parameters
    ----------
    F : (m, 3) int64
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
    n, comp = connected_components(len(F), g.dual_i[same], g.dual_j[same])
    area = np.bincount(comp, weights=A, minlength=n)
    order = np.argsort(-area, kind="stable")
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    seg = rank[comp]
    seg_label = np.zeros(n, dtype=np.int64)
    seg_label[seg] = labels
    return seg, seg_label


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
    previous : (seg_of_face (m,) int64, seg_direction (S, 3) float64), optional
        A previous run's segments: the start labeling maps each face to its
        label closest to the previous direction (face sets may differ).

    Returns
    -------
    Segmentation
    """
    t0 = time.perf_counter()
    g = face_graph(F)
    problem = SegmentationProblem(V, F, g, facesets, energy, no_seam=no_seam)
    if previous is not None and labels0 is None:
        from segment.constraints import labels_from_previous

        labels0 = labels_from_previous(problem, *previous)
    t1 = time.perf_counter()
    res = minimize(problem, expansion, progress, labels0)
    t2 = time.perf_counter()
    labels = res.best.labels
    N, A = face_normals_areas(V, F)
    seg, seg_label = segments_from_labels(F, g, labels, A)
    S = len(seg_label)
    D = facesets.directions[seg_label]
    flipped = (np.einsum("ij,ij->i", N, D[seg]) < 0).astype(np.int64)
    _, mk = problem.lookup(np.arange(len(F)), labels)
    return Segmentation(
        labels=labels,
        segment_of_face=seg,
        seg_label=seg_label,
        seg_direction=D,
        seg_flipped=np.bincount(seg, weights=flipped, minlength=S).astype(np.int64),
        seg_marked=np.bincount(seg, weights=mk.astype(np.int64), minlength=S).astype(np.int64),
        energy=problem.energy(labels),
        violations=check_labeling(problem, labels),
        expansion=res,
        timings_s={"problem": t1 - t0, "expansion": t2 - t1},
    )
