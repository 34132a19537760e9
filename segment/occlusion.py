"""Exact occlusion marks by 2D projection (Herholz et al. 2015, Sec. 5 and 7).

A face of a face set is *marked* when it is flipped (d . n < 0) or when its
projection along d overlaps, with positive area, the projection of another
face of the same set. Sharing an edge or a vertex is not an overlap.

Overlap predicate. Two convex polygons have interiors that do not intersect
iff a line through an edge of one of them separates them (the edges of their
Minkowski difference are their edges). For counter-clockwise triangles P, Q
the test is therefore: P and Q overlap iff for none of the six edges (a, b)
all three vertices x of the other triangle satisfy orient(a, b, x) <= eps.
``orient`` is evaluated relative to the edge's own endpoints, so a vertex
shared by both triangles gives exactly 0: shared edges and vertices never
count as overlaps, without any tolerance on them.

Two exact implementations, which the tests hold to each other and to a
shapely all-pairs reference face for face:

- :func:`winding_marks` (the pipeline's): the coverage of the projection
  plane by a set's faces is the winding number of the set's projected
  outline, so a face is overlapped exactly when the outline enters it or
  covers its centroid twice. Near-linear per face set.
- :func:`overlapped_faces`: every overlapping pair, candidates from a
  uniform grid over the projected bounding boxes (each pair tested in one
  cell only). Also used by the deformation checks, which need no adjacency.

Both are compiled with numba.
"""

from __future__ import annotations

from typing import Literal

import numba as nb
import numpy as np

from segment.geometry import TOL, bucket_boxes, face_neighbours, projection_frame


@nb.njit(cache=True, inline="always")
def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@nb.njit(cache=True)
def _separated_by_edges(P, i, Q, j, eps):
    """True if an edge line of triangle P[i] separates triangle Q[j]."""
    for e in range(3):
        ax, ay = P[i, e, 0], P[i, e, 1]
        bx, by = P[i, (e + 1) % 3, 0], P[i, (e + 1) % 3, 1]
        sep = True
        for k in range(3):
            if _orient(ax, ay, bx, by, Q[j, k, 0], Q[j, k, 1]) > eps:
                sep = False
                break
        if sep:
            return True
    return False


@nb.njit(cache=True)
def triangles_overlap(T, i, j, eps):
    """Positive-area overlap of counter-clockwise 2D triangles T[i] and T[j]."""
    if _separated_by_edges(T, i, T, j, eps):
        return False
    return not _separated_by_edges(T, j, T, i, eps)


@nb.njit(cache=True, nogil=True)
def _overlap_grid(T, valid, eps, out):
    k = T.shape[0]
    if k < 2:
        return
    lo = np.empty((k, 2))
    hi = np.empty((k, 2))
    gx0, gy0, gx1, gy1 = np.inf, np.inf, -np.inf, -np.inf
    area_sum = 0.0
    nvalid = 0
    for t in range(k):
        lo[t, 0] = min(T[t, 0, 0], T[t, 1, 0], T[t, 2, 0])
        lo[t, 1] = min(T[t, 0, 1], T[t, 1, 1], T[t, 2, 1])
        hi[t, 0] = max(T[t, 0, 0], T[t, 1, 0], T[t, 2, 0])
        hi[t, 1] = max(T[t, 0, 1], T[t, 1, 1], T[t, 2, 1])
        if valid[t]:
            gx0 = min(gx0, lo[t, 0])
            gy0 = min(gy0, lo[t, 1])
            gx1 = max(gx1, hi[t, 0])
            gy1 = max(gy1, hi[t, 1])
            area_sum += (hi[t, 0] - lo[t, 0]) * (hi[t, 1] - lo[t, 1])
            nvalid += 1
    if nvalid < 2:
        return
    # cell about the size of an average bounding box, at most ~4 cells per tri
    h = np.sqrt(area_sum / nvalid) * 1.5
    W, H = gx1 - gx0, gy1 - gy0
    if h <= 0.0:
        h = max(W, H, 1e-300)
    nx = min(max(1, int(W / h) + 1), 4096)
    ny = min(max(1, int(H / h) + 1), 4096)
    hx = W / nx if W > 0 else 1.0
    hy = H / ny if H > 0 else 1.0
    # the cells of each triangle's box
    cx0 = np.zeros(k, dtype=np.int64)
    cy0 = np.zeros(k, dtype=np.int64)
    cx1 = np.zeros(k, dtype=np.int64)
    cy1 = np.zeros(k, dtype=np.int64)
    for t in range(k):
        if valid[t]:
            cx0[t] = min(nx - 1, int((lo[t, 0] - gx0) / hx))
            cy0[t] = min(ny - 1, int((lo[t, 1] - gy0) / hy))
            cx1[t] = min(nx - 1, int((hi[t, 0] - gx0) / hx))
            cy1[t] = min(ny - 1, int((hi[t, 1] - gy0) / hy))
    cnt, items = bucket_boxes(cx0, cx1, cy0, cy1, valid, nx, ny)
    for cy in range(ny):
        for cx in range(nx):
            c = cy * nx + cx
            s, e = cnt[c], cnt[c + 1]
            for a in range(s, e):
                i = items[a]
                for b in range(a + 1, e):
                    j = items[b]
                    if out[i] and out[j]:
                        continue
                    # strict bbox overlap
                    if lo[i, 0] >= hi[j, 0] or lo[j, 0] >= hi[i, 0]:
                        continue
                    if lo[i, 1] >= hi[j, 1] or lo[j, 1] >= hi[i, 1]:
                        continue
                    # test each pair in the cell holding the corner of the bbox overlap
                    ox = max(lo[i, 0], lo[j, 0])
                    oy = max(lo[i, 1], lo[j, 1])
                    if min(nx - 1, int((ox - gx0) / hx)) != cx:
                        continue
                    if min(ny - 1, int((oy - gy0) / hy)) != cy:
                        continue
                    if triangles_overlap(T, i, j, eps):
                        out[i] = True
                        out[j] = True


# ---------------------------------------------------------------------------
# Near-linear marks by winding numbers (one face set at a time)
# ---------------------------------------------------------------------------
#
# Orient every projected triangle of a face set counter-clockwise and add up
# their boundaries: the half-edges shared by two faces of the set with
# opposite projected direction cancel, and what is left (the *chain*: the
# set's outline, plus every fold edge twice) is a closed curve whose winding
# number around a point equals the number of projected faces covering it.
# The coverage is constant inside a face f except across chain edges, so f
# (front-facing) is overlapped by another face of the set exactly when
#   (a) a chain edge enters f's open interior (on one side of it the
#       coverage is at least 2), or
#   (b) the coverage at f's centroid is at least 2.
# Both tests touch only the chain edges near f: chain edges are binned into a
# uniform grid, (a) is a segment / open-triangle separating-axis test with
# the same tolerance as :func:`triangles_overlap`, and (b) adds the crossings
# of a segment from the left edge of f's grid cell to its centroid to the
# winding number at that point, which one sweep along each grid row gives.
# Faces with zero projected area take no part (they never overlap).

_ROW_OFFSET = 0.5 - 1.0 / (2.0 * np.pi)  # reference line inside each grid row, off any rational grid


@nb.njit(cache=True, inline="always")
def _side(x):
    """Sign with ties broken to +1 (a consistent symbolic perturbation)."""
    return 1 if x >= 0.0 else -1


@nb.njit(cache=True)
def _segment_enters(px, py, qx, qy, T, t, eps):
    """True if segment pq meets the open interior of CCW triangle T[t]."""
    for e in range(3):
        ax, ay = T[t, e, 0], T[t, e, 1]
        bx, by = T[t, (e + 1) % 3, 0], T[t, (e + 1) % 3, 1]
        if _orient(ax, ay, bx, by, px, py) <= eps and _orient(ax, ay, bx, by, qx, qy) <= eps:
            return False
    o0 = _orient(px, py, qx, qy, T[t, 0, 0], T[t, 0, 1])
    o1 = _orient(px, py, qx, qy, T[t, 1, 0], T[t, 1, 1])
    o2 = _orient(px, py, qx, qy, T[t, 2, 0], T[t, 2, 1])
    if o0 <= eps and o1 <= eps and o2 <= eps:
        return False
    return not (o0 >= -eps and o1 >= -eps and o2 >= -eps)


@nb.njit(cache=True, inline="always")
def _crossing(rx, ry, cx, cy, ax, ay, bx, by):
    """Change of winding number of edge a->b when moving from r to c."""
    if _side(_orient(rx, ry, cx, cy, ax, ay)) == _side(_orient(rx, ry, cx, cy, bx, by)):
        return 0
    sc = _side(_orient(ax, ay, bx, by, cx, cy))
    if _side(_orient(ax, ay, bx, by, rx, ry)) == sc:
        return 0
    return sc


@nb.njit(cache=True, nogil=True)
def winding_marks(uv, F, nbr, area2, flipped, faces, eps, slot, out):
    """Occlusion marks of one face set by winding numbers.

    Parameters
    ----------
    uv : (n, 2) float64
        Vertices projected along the set's direction (``V @ projection_frame(d).T``).
    F : (m, 3) int64
        All faces of the mesh.
    nbr : (m, 3) int32
        ``face_neighbours(F).consistent``: the face across the edge
        from corner i to corner (i + 1) % 3 of f, or -1. Only used to cancel
        twin half-edges; a missing neighbour costs time, never correctness.
    area2 : (m,) float64
        Twice the signed projected area of every face (> 0 counter-clockwise).
    flipped : (m,) bool
        ``d . n < 0`` (marked whatever the overlap).
    faces : (k,) int32 or int64
        The faces of the set.
    eps : float
        Orientation tolerance (as in :func:`triangles_overlap`).
    slot : (m,) int32
        Scratch, all -1 on entry and on exit.
    out : (k,) bool
        Set to the marks: flipped, or front-facing and overlapped in
        projection by another face of the set.
    """
    k = faces.shape[0]
    for a in range(k):
        out[a] = flipped[faces[a]]
    if k < 2:
        return
    lim = 2 * eps
    nvalid = 0
    for a in range(k):
        f = faces[a]
        slot[f] = a
        if abs(area2[f]) > lim:
            nvalid += 1
    if nvalid < 2:
        for a in range(k):
            slot[faces[a]] = -1
        return
    # chain: projected CCW half-edges of valid faces not cancelled by a twin
    # (same orientation in projection, so the twin runs the other way);
    # stored as coordinates ax, ay, bx, by
    EC = np.empty((3 * nvalid, 4))
    ne = 0
    gx0, gy0, gx1, gy1 = np.inf, np.inf, -np.inf, -np.inf
    for a in range(k):
        f = faces[a]
        af = area2[f]
        if abs(af) <= lim:
            continue
        for c in range(3):
            p, q = F[f, c], F[f, (c + 1) % 3]
            gx0 = min(gx0, uv[p, 0])
            gx1 = max(gx1, uv[p, 0])
            gy0 = min(gy0, uv[p, 1])
            gy1 = max(gy1, uv[p, 1])
            g = nbr[f, c]
            if g >= 0 and slot[g] >= 0:
                ag = area2[g]
                if abs(ag) > lim and (ag > 0) == (af > 0):
                    continue
            if af < 0:
                p, q = q, p
            EC[ne, 0] = uv[p, 0]
            EC[ne, 1] = uv[p, 1]
            EC[ne, 2] = uv[q, 0]
            EC[ne, 3] = uv[q, 1]
            ne += 1
    if ne == 0:  # no outline: nothing covers anything twice
        for a in range(k):
            slot[faces[a]] = -1
        return
    # grid of about 4 cells per chain edge (the outline is sparse), with one
    # padding column on the left whose reference points lie outside (winding 0)
    W_, H_ = gx1 - gx0, gy1 - gy0
    cells = max(16, min(4 * ne, 4 * nvalid))
    h = np.sqrt(max(W_ * H_, 1e-300) / cells)
    nx = min(max(1, int(W_ / h) + 1), 2048)
    ny = min(max(1, int(H_ / h) + 1), 2048)
    hx = W_ / nx if W_ > 0 else 1.0
    hy = H_ / ny if H_ > 0 else 1.0
    x0 = gx0 - hx
    nx += 2
    margin = 1e-9
    cnt = np.zeros(nx * ny + 1, dtype=np.int32)
    ecell = np.empty((ne, 4), dtype=np.int32)
    for e in range(ne):
        ax, ay, bx, by = EC[e, 0], EC[e, 1], EC[e, 2], EC[e, 3]
        cx0 = max(0, min(nx - 1, int((min(ax, bx) - x0) / hx - margin)))
        cx1 = max(0, min(nx - 1, int((max(ax, bx) - x0) / hx + margin)))
        cy0 = max(0, min(ny - 1, int((min(ay, by) - gy0) / hy - margin)))
        cy1 = max(0, min(ny - 1, int((max(ay, by) - gy0) / hy + margin)))
        ecell[e, 0], ecell[e, 1], ecell[e, 2], ecell[e, 3] = cx0, cx1, cy0, cy1
        for cy in range(cy0, cy1 + 1):
            for cx in range(cx0, cx1 + 1):
                cnt[cy * nx + cx + 1] += 1
    for c in range(nx * ny):
        cnt[c + 1] += cnt[c]
    fill = cnt[:-1].copy()
    # the edges of each cell, as coordinates in cell order (streamed below)
    IC = np.empty((cnt[-1], 4))
    for e in range(ne):
        for cy in range(ecell[e, 2], ecell[e, 3] + 1):
            for cx in range(ecell[e, 0], ecell[e, 1] + 1):
                c = cy * nx + cx
                t = fill[c]
                IC[t, 0], IC[t, 1], IC[t, 2], IC[t, 3] = EC[e, 0], EC[e, 1], EC[e, 2], EC[e, 3]
                fill[c] += 1
    # winding number at each cell's reference point (left edge, row line)
    Wref = np.zeros(nx * ny, dtype=np.int32)
    for cy in range(ny):
        ry = gy0 + (cy + _ROW_OFFSET) * hy
        w = 0
        for cx in range(nx):
            c = cy * nx + cx
            Wref[c] = w
            rx0 = x0 + cx * hx
            rx1 = x0 + (cx + 1) * hx
            for t in range(cnt[c], cnt[c + 1]):
                if min(IC[t, 1], IC[t, 3]) > ry or max(IC[t, 1], IC[t, 3]) < ry:
                    continue
                w += _crossing(rx0, ry, rx1, ry, IC[t, 0], IC[t, 1], IC[t, 2], IC[t, 3])
    # query every valid, unflipped face: covered twice at its centroid, or
    # entered by the outline (only asked when the centroid is covered once)
    T = np.empty((1, 3, 2))
    for a in range(k):
        if out[a]:
            continue
        f = faces[a]
        if abs(area2[f]) <= lim:
            continue
        ccw = area2[f] > 0
        for c in range(3):
            v = F[f, c] if ccw else F[f, 2 - c]
            T[0, c, 0] = uv[v, 0]
            T[0, c, 1] = uv[v, 1]
        px = (T[0, 0, 0] + T[0, 1, 0] + T[0, 2, 0]) / 3.0
        py = (T[0, 0, 1] + T[0, 1, 1] + T[0, 2, 1]) / 3.0
        cx = max(0, min(nx - 1, int((px - x0) / hx)))
        cy = max(0, min(ny - 1, int((py - gy0) / hy)))
        c = cy * nx + cx
        rx = x0 + cx * hx
        ry = gy0 + (cy + _ROW_OFFSET) * hy
        w = Wref[c]
        for t in range(cnt[c], cnt[c + 1]):
            if (
                max(IC[t, 0], IC[t, 2]) < min(rx, px)
                or min(IC[t, 0], IC[t, 2]) > max(rx, px)
                or max(IC[t, 1], IC[t, 3]) < min(ry, py)
                or min(IC[t, 1], IC[t, 3]) > max(ry, py)
            ):
                continue
            w += _crossing(rx, ry, px, py, IC[t, 0], IC[t, 1], IC[t, 2], IC[t, 3])
        # w >= 2: covered twice, or an outline edge runs through the centroid,
        # which also means an overlap (it enters the open face)
        if w >= 2:
            out[a] = True
            continue
        lx = min(T[0, 0, 0], T[0, 1, 0], T[0, 2, 0])
        hx_ = max(T[0, 0, 0], T[0, 1, 0], T[0, 2, 0])
        ly = min(T[0, 0, 1], T[0, 1, 1], T[0, 2, 1])
        hy_ = max(T[0, 0, 1], T[0, 1, 1], T[0, 2, 1])
        cx0 = max(0, min(nx - 1, int((lx - x0) / hx)))
        cx1 = max(0, min(nx - 1, int((hx_ - x0) / hx)))
        cy0 = max(0, min(ny - 1, int((ly - gy0) / hy)))
        cy1 = max(0, min(ny - 1, int((hy_ - gy0) / hy)))
        hit = False
        for cy in range(cy0, cy1 + 1):
            for cx in range(cx0, cx1 + 1):
                c = cy * nx + cx
                for t in range(cnt[c], cnt[c + 1]):
                    if (
                        min(IC[t, 0], IC[t, 2]) >= hx_
                        or max(IC[t, 0], IC[t, 2]) <= lx
                        or min(IC[t, 1], IC[t, 3]) >= hy_
                        or max(IC[t, 1], IC[t, 3]) <= ly
                    ):
                        continue  # bounding boxes apart: the edge cannot enter
                    if _segment_enters(IC[t, 0], IC[t, 1], IC[t, 2], IC[t, 3], T, 0, eps):
                        hit = True
                        break
                if hit:
                    break
            if hit:
                break
        out[a] = hit
    for a in range(k):
        slot[faces[a]] = -1


def project_triangles(
    V: np.ndarray, F: np.ndarray, d: np.ndarray, uv: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Project triangles along d into the plane's (u, v) frame, counter-clockwise.

    Parameters
    ----------
    V : (n, 3) float64
    F : (k, 3) int64
    d : (3,) float64
        Unit direction.
    uv : (n, 2) float64, optional
        ``V @ projection_frame(d).T`` when the caller already has it (one
        projection per direction serves all its face sets).

    Returns
    -------
    T : (k, 3, 2) float64
        Projected corners, reordered to be counter-clockwise (flipped faces
        project clockwise and are reversed).
    area2 : (k,) float64
        Twice the signed projected area before reordering (> 0 front-facing).
    """
    if uv is None:
        uv = V @ projection_frame(d).T  # project each vertex once: shared corners stay bit-identical
    T = uv[F]
    a, b, c = T[:, 0], T[:, 1], T[:, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    cw = area2 < 0
    T[cw] = T[cw][:, ::-1]
    return T, area2


def overlapped_faces(
    V: np.ndarray, F: np.ndarray, d: np.ndarray, eps: float | None = None, uv: np.ndarray | None = None
) -> np.ndarray:
    """Faces whose projection along d overlaps another face's projection.

    Parameters
    ----------
    V : (n, 3) float64
    F : (k, 3) int64
        The faces of one face set.
    d : (3,) float64
        Unit direction.
    eps : float, optional
        Orientation tolerance (default ``TOL.overlap_area``).
    uv : (n, 2) float64, optional
        Projected vertices (see :func:`project_triangles`).

    Returns
    -------
    (k,) bool
        True where the face overlaps some other face of ``F`` with positive
        area. Faces with zero projected area never overlap.
    """
    eps = TOL.overlap_area if eps is None else eps
    T, area2 = project_triangles(V, F, d, uv)
    valid = np.abs(area2) > 2 * eps
    out = np.zeros(len(F), dtype=np.bool_)
    _overlap_grid(np.ascontiguousarray(T), valid, eps, out)
    return out


def occlusion_marks(
    V: np.ndarray,
    F: np.ndarray,
    N: np.ndarray,
    d: np.ndarray,
    uv: np.ndarray | None = None,
    method: Literal["winding", "pairwise"] = "winding",
) -> np.ndarray:
    """Marks of one face set: flipped (d . n < 0) or overlapped in projection.

    Parameters
    ----------
    V : (n, 3) float64
    F : (k, 3) int64
        Faces of the face set.
    N : (k, 3) float64
        Their unit normals.
    d : (3,) float64
    uv : (n, 2) float64, optional
        Projected vertices (see :func:`project_triangles`).
    method : {"winding", "pairwise"}
        winding (default): :func:`winding_marks`, near-linear; needs the
        set's edge adjacency, built here from ``F``. pairwise: every
        overlapping pair by :func:`overlapped_faces`. Both are exact and agree
        face for face (tests).

    Returns
    -------
    (k,) bool
    """
    flipped = N @ d < -TOL.front_dot
    if method == "pairwise":
        return flipped | overlapped_faces(V, F, d, uv=uv)
    F = np.ascontiguousarray(F, dtype=np.int64)
    return subset_marks(V, F, N, face_neighbours(F).consistent, d, np.arange(len(F)), uv)


def subset_marks(
    V: np.ndarray,
    F: np.ndarray,
    N: np.ndarray,
    nbr: np.ndarray,
    d: np.ndarray,
    faces: np.ndarray,
    uv: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`winding_marks` of the face set ``faces`` of a whole mesh.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    N : (m, 3) float64
        Unit normals of all faces.
    nbr : (m, 3) int32
        ``face_neighbours(F).consistent``.
    d : (3,) float64
    faces : (k,) int32 or int64
    uv : (n, 2) float64, optional
        Projected vertices (see :func:`project_triangles`).

    Returns
    -------
    (k,) bool
    """
    if uv is None:
        uv = V @ projection_frame(d).T
    _, area2 = project_triangles(V, F, d, uv)
    out = np.zeros(len(faces), dtype=np.bool_)
    winding_marks(
        np.ascontiguousarray(uv),
        F,
        nbr,
        area2,
        N @ d < -TOL.front_dot,
        np.ascontiguousarray(faces),
        TOL.overlap_area,
        np.full(len(F), -1, dtype=np.int32),
        out,
    )
    return out


def overlapped_faces_bruteforce(V: np.ndarray, F: np.ndarray, d: np.ndarray, rel_area: float = 1e-9) -> np.ndarray:
    """Reference: all pairs, intersection area computed by shapely.

    An independent implementation for tests: a pair overlaps when the area of
    the intersection polygon exceeds ``rel_area`` times the smaller triangle's
    projected area. Quadratic; small inputs only.
    """
    from shapely import Polygon

    T, area2 = project_triangles(V, F, d)
    polys = [Polygon(t) for t in T]
    k = len(F)
    out = np.zeros(k, dtype=bool)
    for i in range(k):
        if abs(area2[i]) <= 0:
            continue
        for j in range(i + 1, k):
            if abs(area2[j]) <= 0:
                continue
            a = polys[i].intersection(polys[j]).area
            if a > rel_area * min(abs(area2[i]), abs(area2[j])) / 2:
                out[i] = out[j] = True
    return out
