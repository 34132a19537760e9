"""Take failed islands back out of the face sets (Sec. 4.1, 6.5; issue: a deviation
tolerance the pipeline keeps).

The relaxation admits islands into a face set on projected area alone; the
deformation then has to turn them into a height field, and where it cannot,
residual remeshing fills a hole that can swallow a whole limb. After each
deformation the faces that ended up too far from the cast (input to cast
distance over the tolerance) or that lie in a segment that is still no
height field are located, with the islands of flipped faces (in their own
label) that touch them; those faces lose every membership where they are
flipped, so the next labeling, warm-started from this one, covers them
with a label that sees them without turning them around. A face keeps its
memberships when it would be left in no face set. Occlusion marks are
kept: dropping them as well forces far more pieces (CHANGELOG).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deform.deviation import distances_to_surface
from pipeline.meshio import CleanMesh
from pipeline.stages import DeformationStage
from segment.facesets import FaceSets, drop_memberships
from segment.geometry import FaceGraph, connected_components, face_graph, grow_rings
from segment.segments import Segmentation
from segment.visibility import blocked_memberships


@dataclass(frozen=True)
class Offenders:
    """What one deformation left beyond the tolerance.

    Attributes
    ----------
    faces : (m,) bool
        Input faces to take out of their label's face set.
    far_faces : int
        Input faces farther from the cast than the tolerance.
    failing_segments : list of int
        Segments still no height field after deformation.
    max_distance : float
        Largest input-to-cast distance of a face corner or centroid, input units.
    """

    faces: np.ndarray
    far_faces: int
    failing_segments: list[int]
    max_distance: float


def find_offenders(mesh: CleanMesh, seg: Segmentation, dfm: DeformationStage, tol: float) -> Offenders:
    """Faces whose corners or centroid lie farther than ``tol`` (input units)
    from the cast, plus the marked faces of segments that failed C1/C2."""
    V, F = mesh.V, mesh.F
    P = np.concatenate([V, V[F].mean(1)])
    d = distances_to_surface(P, dfm.V, dfm.F, levels=1)
    dv, dc = d[: len(V)], d[len(V):]
    far = (dv[F].max(1) > tol) | (dc > tol)
    failing = dfm.deformation.failing_segments
    faces = far | np.isin(seg.segment_of_face, failing)
    return Offenders(faces, int(far.sum()), list(failing), float(d.max()) if len(d) else 0.0)


def islands(fs: FaceSets, F: np.ndarray, labels: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The faces flipped in their own label (admitted islands) that are offending or
    connected through flipped faces of the same label to one that is.

    Parameters
    ----------
    fs : FaceSets
    F : (m, 3) int64
    labels : (m,) int64
    faces : (m,) bool
        Offending faces.

    Returns
    -------
    (m,) bool
    """
    m = len(labels)
    lab = np.repeat(np.arange(fs.n_labels), np.diff(fs.members_indptr))
    own = lab == labels[fs.members]
    marked = np.zeros(m, dtype=bool)
    marked[fs.members[own & fs.flipped]] = True
    g = face_graph(F)
    keep = marked[g.dual_i] & marked[g.dual_j] & (labels[g.dual_i] == labels[g.dual_j])
    _, comp = connected_components(m, g.dual_i[keep], g.dual_j[keep])
    hit = np.zeros(comp.max() + 1, dtype=bool)
    hit[comp[faces & marked]] = True
    return marked & hit[comp]


def take_out_memberships(fs: FaceSets, drop: np.ndarray) -> tuple[FaceSets, int]:
    """Drop the given memberships ((nnz,) bool) except where a face would be left
    in no set; the face sets and how many were dropped."""
    if drop.any():
        left = np.bincount(fs.members[~drop], minlength=int(fs.members.max()) + 1)
        drop = drop & (left[fs.members] > 0)
    if not drop.any():
        return fs, 0
    return drop_memberships(fs, drop), int(drop.sum())


def take_out(fs: FaceSets, faces: np.ndarray) -> tuple[FaceSets, int]:
    """Drop every membership where the given faces are flipped: wherever they go
    next, they need not be turned around.

    Parameters
    ----------
    fs : FaceSets
    faces : (m,) bool
        Faces to take out of every set where they are flipped.

    Returns
    -------
    FaceSets
        With those memberships dropped (unchanged where a face would be left
        in no set).
    int
        Memberships dropped.
    """
    return take_out_memberships(fs, take_out_mask(fs, faces))


def take_out_mask(fs: FaceSets, faces: np.ndarray) -> np.ndarray:
    """(nnz,) bool: the memberships where the given faces ((m,) bool) are flipped."""
    return faces[fs.members] & fs.flipped


def unreachable(V: np.ndarray, F: np.ndarray, fs: FaceSets, segment_of_face: np.ndarray, segments: list[int],
                min_distance: float) -> np.ndarray:
    """Memberships that keep the given segments' pieces on the cast: a face of
    one of them in any label whose ray along the label's direction hits the
    surface farther than ``min_distance`` (:mod:`segment.visibility`). Every
    label, not only the face's own: otherwise the next labeling may move the
    face into another label that is just as blocked.

    Parameters
    ----------
    V : (n, 3) float64
        Unit-cube vertices (the face sets' frame).
    F : (m, 3) int64
    fs : FaceSets
    segment_of_face : (m,) int64
        The segment of each face.
    segments : list of int
        The pieces blocked by the cast.
    min_distance : float
        Unit-cube units.

    Returns
    -------
    (nnz,) bool
    """
    mine = np.isin(segment_of_face, segments)
    among = mine[fs.members]
    return blocked_memberships(V, F, fs, min_distance, among=among)


def violating_segments(fs: FaceSets, labels: np.ndarray, segment_of_face: np.ndarray,
                       seam_faces: np.ndarray) -> np.ndarray:
    """Memberships that take the smaller segment of each pair meeting at a
    hard-violating seam edge out of its own label, so that the next labeling
    covers those faces differently instead of keeping the seam.

    Parameters
    ----------
    fs : FaceSets
    labels, segment_of_face : (m,) int64
        The labeling and its segments.
    seam_faces : (k, 2) int64
        The two faces of each hard-violating seam edge.

    Returns
    -------
    (nnz,) bool
    """
    if not len(seam_faces):
        return np.zeros(len(fs.members), dtype=bool)
    a, b = segment_of_face[seam_faces[:, 0]], segment_of_face[seam_faces[:, 1]]
    size = np.bincount(segment_of_face)
    small = np.unique(np.where(size[a] <= size[b], a, b))
    lab = np.repeat(np.arange(fs.n_labels), np.diff(fs.members_indptr))
    return np.isin(segment_of_face, small)[fs.members] & (lab == labels[fs.members])


def valid_start(fs: FaceSets, labels: np.ndarray) -> np.ndarray:
    """A warm start over ``fs``: faces whose label no longer holds them take one that does.

    Preference: a label in use where the face is unmarked, then any label where
    it is unmarked, then any label holding it; ties go to the largest set.

    Parameters
    ----------
    fs : FaceSets
    labels : (m,) int64

    Returns
    -------
    (m,) int64
    """
    m, L = len(labels), fs.n_labels
    lab = np.repeat(np.arange(L), np.diff(fs.members_indptr))
    f = fs.members
    holds = np.zeros(m, dtype=bool)
    holds[f[lab == labels[f]]] = True
    if holds.all():
        return labels
    in_use = np.bincount(labels[holds], minlength=L) > 0
    score = (np.where(in_use[lab], 2.0, 0.0) + np.where(fs.marked, 0.0, 1.0)) * 1e12 + fs.area[lab]
    order = np.lexsort((-score, f))  # per face, best membership first
    first = np.ones(len(order), dtype=bool)
    first[1:] = f[order][1:] != f[order][:-1]
    best = np.full(m, -1, dtype=np.int64)
    best[f[order][first]] = lab[order][first]
    out = labels.copy()
    fix = ~holds & (best >= 0)
    out[fix] = best[fix]
    return out


def frozen_outside(fs: FaceSets, g: FaceGraph, labels: np.ndarray, faces: np.ndarray, rings: int) -> np.ndarray:
    """(nnz,) bool: the memberships that let a face farther than ``rings`` face
    rings from ``faces`` ((m,) bool) change its label, so that the next
    labeling can only change near those faces (a local round: a global one
    moves seams everywhere and trades one stuck piece for others).

    Parameters
    ----------
    fs : FaceSets
    g : FaceGraph
        The mesh's dual graph.
    labels : (m,) int64
        The current labeling; every face keeps its own label's membership.
    faces : (m,) bool
        Faces the round is about.
    rings : int
        Face rings (across shared edges) around them that may change too.
    """
    near = grow_rings(faces, g.dual_i, g.dual_j, rings)
    lab = np.repeat(np.arange(fs.n_labels), np.diff(fs.members_indptr))
    return ~near[fs.members] & (lab != labels[fs.members])
