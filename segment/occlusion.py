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

Candidate pairs come from a uniform grid over the projected bounding boxes
(each pair is tested in one cell only), compiled with numba.
"""

from __future__ import annotations

from typing import Literal

import numba as nb
import numpy as np

from segment.geometry import TOL, face_graph, face_neighbours, projection_frame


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
    if _separated_by_edges(T, j, T, i, eps):
        return False
    return True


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
    # count cells per triangle
    cnt = np.zeros(nx * ny + 1, dtype=np.int64)
    cx0 = np.empty(k, dtype=np.int64)
    cy0 = np.empty(k, dtype=np.int64)
    cx1 = np.empty(k, dtype=np.int64)
    cy1 = np.empty(k, dtype=np.int64)
    for t in range(k):
        if not valid[t]:
            continue
        cx0[t] = min(nx - 1, int((lo[t, 0] - gx0) / hx))
        cy0[t] = min(ny - 1, int((lo[t, 1] - gy0) / hy))
        cx1[t] = min(nx - 1, int((hi[t, 0] - gx0) / hx))
        cy1[t] = min(ny - 1, int((hi[t, 1] - gy0) / hy))
        for cy in range(cy0[t], cy1[t] + 1):
            for cx in range(cx0[t], cx1[t] + 1):
                cnt[cy * nx + cx + 1] += 1
    for c in range(nx * ny):
        cnt[c + 1] += cnt[c]
    fill = cnt[:-1].copy()
    items = np.empty(cnt[-1], dtype=np.int64)
    for t in range(k):
        if not valid[t]:
            continue
        for cy in range(cy0[t], cy1[t] + 1):
            for cx in range(cx0[t], cx1[t] + 1):
                c = cy * nx + cx
                items[fill[c]] = t
                fill[c] += 1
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
    if o0 >= -eps and o1 >= -eps and o2 >= -eps:
        return False
    return True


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
    nbr : (m, 3) int64
        ``nbr[f, i]``: the face across the edge from corner i to corner
        (i + 1) % 3 of f, or -1 (boundary or non-manifold edge).
    area2 : (m,) float64
        Twice the signed projected area of every face (> 0 counter-clockwise).
    flipped : (m,) bool
        ``d . n < 0`` (marked whatever the overlap).
    faces : (k,) int64
        The faces of the set.
    eps : float
        Orientation tolerance (as in :func:`triangles_overlap`).
    slot : (m,) int64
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
    for a in range(k):
        slot[faces[a]] = a
    # projected CCW corners, validity, bounding box
    T = np.empty((k, 3, 2))
    valid = np.zeros(k, dtype=np.bool_)
    gx0, gy0, gx1, gy1 = np.inf, np.inf, -np.inf, -np.inf
    bbox_sum = 0.0
    nvalid = 0
    for a in range(k):
        f = faces[a]
        ccw = area2[f] > 0
        for c in range(3):
            v = F[f, c] if ccw else F[f, 2 - c]
            T[a, c, 0] = uv[v, 0]
            T[a, c, 1] = uv[v, 1]
        if abs(area2[f]) > 2 * eps:
            valid[a] = True
            nvalid += 1
            lx = min(T[a, 0, 0], T[a, 1, 0], T[a, 2, 0])
            hx_ = max(T[a, 0, 0], T[a, 1, 0], T[a, 2, 0])
            ly = min(T[a, 0, 1], T[a, 1, 1], T[a, 2, 1])
            hy_ = max(T[a, 0, 1], T[a, 1, 1], T[a, 2, 1])
            gx0 = min(gx0, lx)
            gx1 = max(gx1, hx_)
            gy0 = min(gy0, ly)
            gy1 = max(gy1, hy_)
            bbox_sum += (hx_ - lx) * (hy_ - ly)
    if nvalid < 2:
        for a in range(k):
            slot[faces[a]] = -1
        return
    # chain: projected CCW half-edges of valid faces not cancelled by a twin
    E = np.empty((3 * nvalid, 2), dtype=np.int64)
    ne = 0
    for a in range(k):
        if not valid[a]:
            continue
        f = faces[a]
        for c in range(3):
            p, q = F[f, c], F[f, (c + 1) % 3]
            if area2[f] < 0:
                p, q = q, p
            g = nbr[f, c]
            if g >= 0 and slot[g] >= 0 and valid[slot[g]]:
                # twin's projected CCW half-edge on {p, q}
                cancel = False
                for c2 in range(3):
                    x, y = F[g, c2], F[g, (c2 + 1) % 3]
                    if area2[g] < 0:
                        x, y = y, x
                    if x == q and y == p:
                        cancel = True
                if cancel:
                    continue
            E[ne, 0] = p
            E[ne, 1] = q
            ne += 1
    if ne == 0:  # no outline: nothing covers anything twice
        for a in range(k):
            slot[faces[a]] = -1
        return
    # grid: one padding column on the left so that the reference point of
    # column 0 lies outside the chain (winding 0)
    h = np.sqrt(bbox_sum / nvalid) * 1.5
    W_, H_ = gx1 - gx0, gy1 - gy0
    if h <= 0.0:
        h = max(W_, H_, 1e-300)
    nx = min(max(1, int(W_ / h) + 1), 2048)
    ny = min(max(1, int(H_ / h) + 1), 2048)
    while nx * ny > 4 * nvalid + 64:
        nx = max(1, nx // 2)
        ny = max(1, ny // 2)
    hx = W_ / nx if W_ > 0 else 1.0
    hy = H_ / ny if H_ > 0 else 1.0
    x0 = gx0 - hx
    nx += 2  # left and right padding
    margin = 1e-9
    cnt = np.zeros(nx * ny + 1, dtype=np.int64)
    ex0 = np.empty(ne, dtype=np.int64)
    ex1 = np.empty(ne, dtype=np.int64)
    ey0 = np.empty(ne, dtype=np.int64)
    ey1 = np.empty(ne, dtype=np.int64)
    for e in range(ne):
        ax, ay = uv[E[e, 0], 0], uv[E[e, 0], 1]
        bx, by = uv[E[e, 1], 0], uv[E[e, 1], 1]
        ex0[e] = max(0, min(nx - 1, int((min(ax, bx) - x0) / hx - margin)))
        ex1[e] = max(0, min(nx - 1, int((max(ax, bx) - x0) / hx + margin)))
        ey0[e] = max(0, min(ny - 1, int((min(ay, by) - gy0) / hy - margin)))
        ey1[e] = max(0, min(ny - 1, int((max(ay, by) - gy0) / hy + margin)))
        for cy in range(ey0[e], ey1[e] + 1):
            for cx in range(ex0[e], ex1[e] + 1):
                cnt[cy * nx + cx + 1] += 1
    for c in range(nx * ny):
        cnt[c + 1] += cnt[c]
    fill = cnt[:-1].copy()
    items = np.empty(cnt[-1], dtype=np.int64)
    for e in range(ne):
        for cy in range(ey0[e], ey1[e] + 1):
            for cx in range(ex0[e], ex1[e] + 1):
                c = cy * nx + cx
                items[fill[c]] = e
                fill[c] += 1
    # winding number at each cell's reference point (left edge, row line)
    Wref = np.zeros(nx * ny, dtype=np.int64)
    for cy in range(ny):
        ry = gy0 + (cy + _ROW_OFFSET) * hy
        w = 0
        for cx in range(nx):
            c = cy * nx + cx
            Wref[c] = w
            rx0 = x0 + cx * hx
            rx1 = x0 + (cx + 1) * hx
            for s in range(cnt[c], cnt[c + 1]):
                e = items[s]
                w += _crossing(rx0, ry, rx1, ry, uv[E[e, 0], 0], uv[E[e, 0], 1], uv[E[e, 1], 0], uv[E[e, 1], 1])
    # query every valid, unflipped face
    for a in range(k):
        if not valid[a] or out[a]:
            continue
        lx = min(T[a, 0, 0], T[a, 1, 0], T[a, 2, 0])
        hx_ = max(T[a, 0, 0], T[a, 1, 0], T[a, 2, 0])
        ly = min(T[a, 0, 1], T[a, 1, 1], T[a, 2, 1])
        hy_ = max(T[a, 0, 1], T[a, 1, 1], T[a, 2, 1])
        cx0 = max(0, min(nx - 1, int((lx - x0) / hx)))
        cx1 = max(0, min(nx - 1, int((hx_ - x0) / hx)))
        cy0 = max(0, min(ny - 1, int((ly - gy0) / hy)))
        cy1 = max(0, min(ny - 1, int((hy_ - gy0) / hy)))
        hit = False
        for cy in range(cy0, cy1 + 1):
            for cx in range(cx0, cx1 + 1):
                c = cy * nx + cx
                for s in range(cnt[c], cnt[c + 1]):
                    e = items[s]
                    if _segment_enters(uv[E[e, 0], 0], uv[E[e, 0], 1], uv[E[e, 1], 0], uv[E[e, 1], 1], T, a, eps):
                        hit = True
                        break
                if hit:
                    break
            if hit:
                break
        if not hit:
            px = (T[a, 0, 0] + T[a, 1, 0] + T[a, 2, 0]) / 3.0
            py = (T[a, 0, 1] + T[a, 1, 1] + T[a, 2, 1]) / 3.0
            cx = max(0, min(nx - 1, int((px - x0) / hx)))
            cy = max(0, min(ny - 1, int((py - gy0) / hy)))
            c = cy * nx + cx
            rx = x0 + cx * hx
            ry = gy0 + (cy + _ROW_OFFSET) * hy
            w = Wref[c]
            for s in range(cnt[c], cnt[c + 1]):
                e = items[s]
                w += _crossing(rx, ry, px, py, uv[E[e, 0], 0], uv[E[e, 0], 1], uv[E[e, 1], 0], uv[E[e, 1], 1])
            hit = w >= 2
        out[a] = hit
    for a in range(k):
        slot[faces[a]] = -1


def project_triangles(V: np.ndarray, F: np.ndarray, d: np.ndarray, uv: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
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


def overlapped_faces(V: np.ndarray, F: np.ndarray, d: np.ndarray, eps: float | None = None,
                     uv: np.ndarray | None = None) -> np.ndarray:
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
    if uv is None:
        uv = V @ projection_frame(d).T
    _, area2 = project_triangles(V, F, d, uv)
    nbr = face_neighbours(face_graph(F))
    out = np.zeros(len(F), dtype=np.bool_)
    slot = np.full(len(F), -1, dtype=np.int64)
    winding_marks(np.ascontiguousarray(uv), F, nbr, area2, flipped, np.arange(len(F), dtype=np.int64),
                  TOL.overlap_area, slot, out)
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
