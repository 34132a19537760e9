"""User constraints on the segmentation (Herholz et al. 2015, Sec. 5.3).

- No-seam region: no seam edge may touch its faces (a hard pairwise term).
- No-deformation region: its faces may only take labels they satisfy exactly
  (unmarked: front-facing and not occluded in that face set), and their
  vertices stay fixed in the deformation (Sec. 6).

Regions come as face indices or as brush strokes (points with a radius in
input units, selecting faces by Euclidean distance of their centroid or by
geodesic distance along the mesh). Feasibility is checked before the
optimizer runs: every no-deformation face keeps at least one label, and every
connected no-seam region fits inside one face set (otherwise a seam would
have to cross it). Failures raise :class:`InfeasibleConstraints` naming the
region.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from segment.facesets import FaceSets, drop_memberships
from segment.geometry import FaceGraph, connected_components


class InfeasibleConstraints(ValueError):
    """The constraints cannot all hold; the message names the region."""


@dataclass(frozen=True)
class Stroke:
    """A brush stroke.

    Attributes
    ----------
    points : (k, 3) float64
        Stroke samples, input units.
    radius : float
        Brush radius, input units.
    metric : {"euclidean", "geodesic"}
    """

    points: np.ndarray
    radius: float
    metric: str = "euclidean"


def stroke_faces(V: np.ndarray, F: np.ndarray, stroke: Stroke) -> np.ndarray:
    """(m,) bool: faces a stroke selects.

    Euclidean: centroid within ``radius`` of a stroke point or of the
    polyline between consecutive points. Geodesic: the mean of the face's
    corner distances along the mesh edges (Dijkstra over vertices, from the
    vertex nearest each stroke point) within ``radius``.
    """
    C = V[F].mean(axis=1)
    P = np.atleast_2d(np.asarray(stroke.points, dtype=np.float64))
    if stroke.metric == "euclidean":
        if len(P) == 1:
            dist = np.linalg.norm(C - P[0], axis=1)
        else:
            a, b = P[:-1], P[1:]
            ab = b - a
            L2 = np.maximum((ab * ab).sum(1), 1e-300)
            # distance from each centroid to each polyline segment (chunked)
            dist = np.full(len(C), np.inf)
            for s in range(len(a)):
                t = np.clip(((C - a[s]) @ ab[s]) / L2[s], 0.0, 1.0)
                dist = np.minimum(dist, np.linalg.norm(C - (a[s] + t[:, None] * ab[s]), axis=1))
        return dist <= stroke.radius
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    G = sp.coo_matrix((w, (E[:, 0], E[:, 1])), shape=(len(V), len(V))).tocsr()
    G = G.maximum(G.T)
    from scipy.spatial import cKDTree

    src = np.unique(cKDTree(V).query(P)[1])
    dv = dijkstra(G, directed=False, indices=src, limit=stroke.radius * 1.5, min_only=True)
    return dv[F].mean(axis=1) <= stroke.radius  # face distance: mean of its corners' (inf beyond the limit)


def restrict_facesets(fs: FaceSets, no_deform: np.ndarray) -> FaceSets:
    """Drop (face, label) memberships where a no-deformation face is marked.

    Parameters
    ----------
    fs : FaceSets
    no_deform : (m,) bool
    """
    drop = no_deform[fs.members] & fs.marked
    return drop_memberships(fs, drop) if drop.any() else fs


def check_feasible(
    fs: FaceSets,
    g: FaceGraph,
    m: int,
    no_seam: np.ndarray | None,
    no_deform: np.ndarray | None,
    names: dict[str, list[tuple[str, np.ndarray]]] | None = None,
) -> None:
    """Raise :class:`InfeasibleConstraints` for an obviously infeasible set of constraints.

    Parameters
    ----------
    fs : FaceSets
        Face sets after :func:`restrict_facesets`.
    g : FaceGraph
    m : int
        Faces.
    no_seam, no_deform : (m,) bool or None
    names : dict, optional
        ``{"no_seam": [(name, mask), ...], "no_deform": [...]}``: the user's
        regions, to name the faulty one in the message.
    """
    names = names or {}
    covered = np.zeros(m, dtype=bool)
    covered[fs.members] = True
    if no_deform is not None and (no_deform & ~covered).any():
        bad = np.flatnonzero(no_deform & ~covered)
        region = _which(names.get("no_deform", []), bad)
        raise InfeasibleConstraints(
            f"no-deformation region {region}: {len(bad)} of its faces (e.g. face {int(bad[0])}) are occluded or "
            "back-facing for every sampled direction, so they cannot stay undeformed"
        )
    if no_seam is None or not no_seam.any():
        return
    keep = no_seam[g.dual_i] & no_seam[g.dual_j]
    n, comp = connected_components(m, g.dual_i[keep], g.dual_j[keep])
    faces = np.flatnonzero(no_seam)
    comp_ids, comp_size = np.unique(comp[faces], return_counts=True)
    # per (component, label): how many of the component's faces the label holds
    lab = np.repeat(np.arange(fs.n_labels), np.diff(fs.members_indptr))
    sel = no_seam[fs.members]
    key = comp[fs.members[sel]] * fs.n_labels + lab[sel]
    uk, cnt = np.unique(key, return_counts=True)
    size_of = dict(zip(comp_ids.tolist(), comp_size.tolist(), strict=False))
    ok = {
        int(k // fs.n_labels)
        for k, c in zip(uk.tolist(), cnt.tolist(), strict=False)
        if c == size_of[int(k // fs.n_labels)]
    }
    for c in comp_ids.tolist():
        if c not in ok:
            bad = faces[comp[faces] == c]
            region = _which(names.get("no_seam", []), bad)
            raise InfeasibleConstraints(
                f"no-seam region {region} ({len(bad)} connected faces around face {int(bad[0])}) is not a height "
                "field for any sampled direction, so a seam would have to cross it; make it smaller"
            )


def _which(regions: list[tuple[str, np.ndarray]], faces: np.ndarray) -> str:
    for name, mask in regions:
        if mask[faces].any():
            return name
    return "(unnamed)"


def labels_from_previous(problem, seg_of_face: np.ndarray, segment_directions: np.ndarray) -> np.ndarray:
    """A start labeling from a previous run's segments (face sets may differ).

    Each face takes, among the labels that may hold it, the one whose
    direction is closest to its previous segment's direction.

    Parameters
    ----------
    problem : SegmentationProblem
    seg_of_face : (m,) int64
        Previous segment per face (same mesh).
    segment_directions : (S, 3) float64
        Previous segment directions.

    Returns
    -------
    (m,) int64
    """
    owner = np.repeat(np.arange(problem.m), np.diff(problem.face_indptr))
    dots = np.einsum("ij,ij->i", problem.D[problem.face_labels], segment_directions[seg_of_face][owner])
    best = np.maximum.reduceat(dots, problem.face_indptr[:-1])
    # first position per face reaching its maximum
    hit = dots >= best[owner] - 1e-15
    pos = np.flatnonzero(hit)
    first = pos[np.r_[True, owner[pos][1:] != owner[pos][:-1]]]
    return problem.face_labels[first].astype(np.int64)


def seed_no_seam(problem, labels: np.ndarray) -> np.ndarray:
    """Start labeling with every no-seam region inside one label (Sec. 5.3).

    A seam touches a region when it runs along an edge of one of the
    region's faces, so a region is free of seams exactly when it and its
    edge-neighbours share a label. Each connected component of the region
    grown by that one ring takes the label that holds all of it and already
    labels most of it; where no label holds the grown component, the
    component itself is seeded the same way (its rim then stays a reported
    violation unless expansion moves fix it). Expansion moves starting here
    only put a seam back on the region at the price of a hard violation.

    Parameters
    ----------
    problem : SegmentationProblem
        With ``problem.no_seam`` (m,) bool or None.
    labels : (m,) int64
        A labeling (each face's label holds it).

    Returns
    -------
    (m,) int64
        ``labels`` with the regions relabeled (a copy; ``labels`` itself
        when there is no region).
    """
    ns = problem.no_seam
    if ns is None:
        return labels
    m, L, ei, ej = problem.m, problem.L, problem.ei, problem.ej
    touch = ns[ei] | ns[ej]
    grown = ns.copy()
    grown[ei[touch]] = True
    grown[ej[touch]] = True
    owner = np.repeat(np.arange(m), np.diff(problem.face_indptr))
    out = labels.copy()
    done = np.zeros(m, dtype=bool)
    for mask in (grown, ns):
        mask = mask & ~done
        if not mask.any():
            continue
        keep = mask[ei] & mask[ej]
        _, comp = connected_components(m, ei[keep], ej[keep])
        faces = np.flatnonzero(mask)
        size = np.bincount(comp[faces], minlength=m)
        sel = mask[owner]
        key = comp[owner[sel]] * L + problem.face_labels[sel]
        uk, cnt = np.unique(key, return_counts=True)
        full = uk[cnt == size[uk // L]]  # (component, label) pairs where the label holds the whole component
        if not len(full):
            continue
        # score: faces of the component the label already has
        cur = comp[faces] * L + labels[faces]
        pos = np.searchsorted(full, cur).clip(0, len(full) - 1)
        have = np.bincount(pos[full[pos] == cur], minlength=len(full))
        c_of = full // L
        order = np.lexsort((-have, c_of))  # per component, the best-scored label first
        first = order[np.r_[True, c_of[order][1:] != c_of[order][:-1]]]
        pick = np.full(m, -1, dtype=np.int64)
        pick[c_of[first]] = full[first] % L
        ok = pick[comp[faces]] >= 0
        out[faces[ok]] = pick[comp[faces[ok]]]
        done[faces[ok]] = True
    return out
