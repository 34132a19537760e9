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

import numba as nb
import numpy as np

from segment.geometry import TOL, projection_frame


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


def occlusion_marks(V: np.ndarray, F: np.ndarray, N: np.ndarray, d: np.ndarray, uv: np.ndarray | None = None) -> np.ndarray:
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

    Returns
    -------
    (k,) bool
    """
    flipped = N @ d < -TOL.front_dot
    return flipped | overlapped_faces(V, F, d, uv=uv)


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
