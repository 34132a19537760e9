"""Residual remeshing (Herholz et al. 2015, Sec. 6.4).

Where faces of a segment still have d . n < 0 after deformation, the segment
is projected along d, the violating triangles (grown by one ring, more if
needed, so the hole boundary projects to a simple polygon) are deleted, and
each hole is triangulated in the plane. The triangulation keeps the hole's
interior vertices that lie on the upper envelope of the deleted faces (the
layer a piece pulled along +d touches; Sec. 6.4 interpolates heights, which
flattens every detail of a large hole), each at its own height, and no new
vertex is needed. Every new triangle is counter-clockwise in the plane, hence
d . n > 0 when lifted, and the fill is a height field over the hole polygon.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from segment.geometry import connected_components, face_normals_areas, projection_frame


@dataclass
class RemeshResult:
    """Remeshed segment.

    Attributes
    ----------
    F : (k, 3) int64
        New faces over the same vertex array.
    holes : int
        Holes retriangulated.
    failed_regions : int
        Violating regions that could not be fixed (boundary never simple).
    """

    F: np.ndarray
    holes: int
    failed_regions: int


def _boundary_loop(F: np.ndarray) -> list[int] | None:
    """Vertex loop of the boundary of a face patch, or None if not one simple loop."""
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = {}
    for a, b in he:
        key[(int(a), int(b))] = True
    bnd = [(a, b) for (a, b) in key if (b, a) not in key]
    if not bnd:
        return None
    nxt: dict[int, int] = {}
    for a, b in bnd:
        if a in nxt:
            return None  # vertex with two outgoing boundary edges: pinched
        nxt[a] = b
    start = bnd[0][0]
    loop = [start]
    v = nxt[start]
    while v != start:
        loop.append(v)
        if v not in nxt or len(loop) > len(bnd):
            return None
        v = nxt[v]
    if len(loop) != len(bnd):
        return None  # several loops (annulus): not a disk
    return loop


def _fill_distance(rest: np.ndarray, F_old: np.ndarray, V: np.ndarray, F_new: np.ndarray) -> float:
    """Two-sided distance between the replaced input faces (rest positions) and the fill."""
    from deform.deviation import distances_to_surface, surface_samples

    a = distances_to_surface(surface_samples(rest, F_old, 1), V, F_new, levels=1)
    b = distances_to_surface(surface_samples(V, F_new, 1), rest, F_old, levels=1)
    return float(max(a.max(), b.max()))


def _orient2d(P: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Twice the signed area of each triangle T (k, 3) over plane points P (n, 2)."""
    a, b, c = P[T[:, 0]], P[T[:, 1]], P[T[:, 2]]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


def _barycentric(P: np.ndarray, T: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """(q, k, 3) barycentric coordinates of points Q (q, 2) in triangles T (k, 3) over P;
    NaN for degenerate triangles."""
    a, b, c = P[T[:, 0]], P[T[:, 1]], P[T[:, 2]]
    area = _orient2d(P, T)
    area = np.where(np.abs(area) > 0, area, np.nan)

    def o(u, v):  # twice the signed area of (u, v, q) for every q and triangle
        return ((v[None, :, 0] - u[None, :, 0]) * (Q[:, None, 1] - u[None, :, 1])
                - (v[None, :, 1] - u[None, :, 1]) * (Q[:, None, 0] - u[None, :, 0]))

    return np.stack([o(b, c), o(c, a), o(a, b)], axis=-1) / area[None, :, None]


def upper_envelope_vertices(uv: np.ndarray, h: np.ndarray, F: np.ndarray, candidates: np.ndarray,
                            eps: float) -> np.ndarray:
    """The candidates no face of F lies above: no face not incident to vertex v
    covers v's projection at a height over ``h[v] + eps``.

    Parameters
    ----------
    uv : (n, 2) float64
        Vertices projected to the plane orthogonal to d.
    h : (n,) float64
        Heights along d.
    F : (k, 3) int64
    candidates : (c,) int64
        Vertex ids to test.
    eps : float
        Height tolerance.

    Returns
    -------
    (c',) int64
        The candidates on the upper envelope.
    """
    keep = np.ones(len(candidates), dtype=bool)
    for lo in range(0, len(candidates), max(1, 200_000 // max(len(F), 1))):
        q = candidates[lo: lo + max(1, 200_000 // max(len(F), 1))]
        lam = _barycentric(uv, F, uv[q])
        inside = np.nanmin(lam, axis=-1) > -1e-12
        above = np.einsum("qkj,kj->qk", np.nan_to_num(lam), h[F]) > h[q][:, None] + eps
        incident = (F[None, :, :] == q[:, None, None]).any(-1)
        keep[lo: lo + len(q)] = ~(inside & above & ~incident).any(1)
    return candidates[keep]


def _insert(uv: np.ndarray, T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Split the triangle strictly containing each point into three (T stays counter-clockwise)."""
    T = T.copy()
    for p in points:
        lam = _barycentric(uv, T, uv[p][None])[0]
        k = np.flatnonzero(np.nanmin(lam, axis=1) > 1e-9)
        if not len(k):
            continue
        a, b, c = T[k[0]]
        T[k[0]] = (a, b, p)
        T = np.concatenate([T, [[b, c, p], [c, a, p]]])
    return T


def _delaunay_fill(uv: np.ndarray, loop: np.ndarray, points: np.ndarray, area: float) -> np.ndarray | None:
    """Delaunay triangulation of the loop's and the points' projections clipped to
    the loop polygon, counter-clockwise; None unless it keeps every loop edge and
    covers the polygon's ``area`` exactly."""
    from scipy.spatial import Delaunay, QhullError

    ids = np.concatenate([loop, points])
    try:
        tri = Delaunay(uv[ids])
    except (QhullError, ValueError):
        return None
    T = ids[tri.simplices]
    from shapely import Polygon, contains_xy

    c = uv[T].mean(1)
    T = T[contains_xy(Polygon(uv[loop]), c[:, 0], c[:, 1])]
    a2 = _orient2d(uv, T)
    T = np.where((a2 < 0)[:, None], T[:, ::-1], T)
    edges = {(int(a), int(b)) for t in T for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
    ring = zip(loop.tolist(), np.roll(loop, -1).tolist(), strict=True)
    if not all((a, b) in edges or (b, a) in edges for a, b in ring):
        return None
    if abs(0.5 * np.abs(a2).sum() - area) > 1e-9 * max(area, 1e-300) + 1e-15 or (np.abs(a2) <= 0).any():
        return None
    return T


def envelope_fill(V: np.ndarray, F_region: np.ndarray, loop: np.ndarray, frame: np.ndarray, d: np.ndarray,
                  boundary_fill: np.ndarray, area: float) -> np.ndarray:
    """A hole's fill through the deleted faces' upper-envelope vertices.

    Parameters
    ----------
    V : (n, 3) float64
    F_region : (k, 3) int64
        The faces the fill replaces.
    loop : (b,) int64
        The hole's boundary loop (a simple polygon in projection).
    frame : (2, 3) float64
        Projection frame of d.
    d : (3,) float64
    boundary_fill : (t, 3) int64
        A counter-clockwise triangulation of the loop alone (the fallback).
    area : float
        The loop polygon's area in the plane.

    Returns
    -------
    (t', 3) int64
        Counter-clockwise in the plane, over the loop and kept vertices.
    """
    uv, h = V @ frame.T, V @ d
    inner = np.setdiff1d(np.unique(F_region), loop)
    if not len(inner):
        return boundary_fill
    scale = float(np.ptp(uv[loop], axis=0).max())
    keep = upper_envelope_vertices(uv, h, F_region, inner, 1e-9 * scale)
    if not len(keep):
        return boundary_fill
    T = _delaunay_fill(uv, np.asarray(loop), keep, area)
    return T if T is not None else _insert(uv, boundary_fill, keep)


def remesh_violations(V: np.ndarray, F: np.ndarray, d: np.ndarray, tol: float = 0.0, max_grow: int = 6,
                      rest: np.ndarray | None = None, max_fill_distance: float | None = None) -> RemeshResult:
    """Delete faces with d . n < -tol and retriangulate their holes in the plane.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        One segment's faces.
    d : (3,) float64
        Unit direction.
    tol : float
        Faces with ``d . n >= -tol`` are kept as they are.
    max_grow : int
        Rings a region may grow to get a simple hole boundary.
    rest : (n, 3) float64, optional
        The segment's vertices before deformation (the input surface).
    max_fill_distance : float, optional
        With ``rest``: a hole is filled only when the input faces it replaces
        (at their rest positions) and the new triangles lie within this
        distance of each other, both ways; otherwise the region is left as
        it is and counted as failed (a limb is never cut off).

    Returns
    -------
    RemeshResult
    """
    from shapely import Polygon, constrained_delaunay_triangles

    N, _ = face_normals_areas(V, F)
    bad = N @ d < -tol
    if not bad.any():
        return RemeshResult(F.copy(), 0, 0)
    frame = projection_frame(d)
    uv = V @ frame.T
    # regions: faces sharing a vertex
    m = len(F)
    vf_i = np.repeat(np.arange(m), 3)
    vf_v = F.ravel()
    keep = np.ones(m, dtype=bool)
    new_faces: list[np.ndarray] = []
    holes = failed = 0
    bidx = np.flatnonzero(bad)
    # face-face via shared vertices among bad faces
    import scipy.sparse as sp

    inc = sp.csr_matrix((np.ones(3 * m), (vf_i, vf_v)), shape=(m, len(V)))
    adj = (inc @ inc.T).tocsr()
    sub = adj[bidx][:, bidx].tocoo()
    n_reg, lab = connected_components(len(bidx), sub.row, sub.col)
    removed = np.zeros(m, dtype=bool)
    for r in range(n_reg):
        region = np.zeros(m, dtype=bool)
        region[bidx[lab == r]] = True
        region &= ~removed
        done = False
        for _ in range(max_grow + 1):
            # grow one ring (faces sharing a vertex)
            region = np.asarray(adj[np.flatnonzero(region)].sum(axis=0)).ravel() > 0
            region &= ~removed
            loop = _boundary_loop(F[region])
            if loop is None:
                continue
            poly = Polygon(uv[loop])
            if not poly.is_valid or poly.area <= 0:
                continue
            tris = constrained_delaunay_triangles(poly)
            pts = {tuple(np.round(uv[v], 15)): v for v in loop}
            out = []
            ok = True
            for t in tris.geoms:
                c = np.asarray(t.exterior.coords)[:3]
                try:
                    ids = [pts[tuple(p)] for p in np.round(c, 15).tolist()]
                except KeyError:
                    ok = False
                    break
                a2 = (c[1, 0] - c[0, 0]) * (c[2, 1] - c[0, 1]) - (c[1, 1] - c[0, 1]) * (c[2, 0] - c[0, 0])
                out.append(ids if a2 > 0 else ids[::-1])
            if not ok or not out:
                continue
            fill = envelope_fill(V, F[region], np.asarray(loop), frame, d, np.array(out, dtype=np.int64),
                                 float(poly.area))
            if max_fill_distance is not None and rest is not None and \
                    _fill_distance(rest, F[region], V, fill) > max_fill_distance:
                break  # growing further only removes more of the input
            new_faces.append(fill)
            removed |= region
            holes += 1
            done = True
            break
        if not done:
            failed += 1
    keep &= ~removed
    Fn = np.concatenate([F[keep]] + new_faces) if new_faces else F[keep]
    return RemeshResult(Fn, holes, failed)
