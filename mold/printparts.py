"""Printable parts with planar bases (Herholz et al. 2015, Sec. 8.5).

In print mode every segment satisfies d . n >= -cos(alpha_hang) (Eq. 17) and
its seams are nearly orthogonal to d (Eq. 18). A part is its segment closed
by base caps: each boundary loop is triangulated in the plane orthogonal to
d (constrained Delaunay on the loop's projection, or a fan around the loop's
centroid when the projection is not a simple polygon), oriented so that
every boundary edge is shared in opposite directions, which makes the part
watertight by construction.

Support: a face needs support when it overhangs more than alpha_hang
(d . n < -cos alpha_hang) and does not lie on the build plate (all corners
within ``plate_tol`` of the part's lowest point along d). The same measure
on the whole model, minimised over many print directions, is the reference
"best single orientation" the parts are compared with (as the
support-minimising segmentation papers report support).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from segment.geometry import face_normals_areas, projection_frame


@dataclass(frozen=True)
class PrintPart:
    """One printable part.

    Attributes
    ----------
    V : (n, 3) float64
        Vertices (world frame, input units).
    F : (m, 3) int64
        Outward triangles; the first ``n_surface`` are the segment's.
    n_surface : int
    direction : (3,) float64
        Print direction (build plate normal, pointing up).
    overhang_area : float
        Area that would still need support, input units squared.
    base_loops : int
    fan_caps : int
        Loops whose projection was not simple (fan triangulation used).
    watertight : bool
        Every half-edge paired with its opposite (closed and consistently wound).
    volume : float
        Signed enclosed volume, input units cubed: negative when the surface
        closes around the outside (a bowl's inner face capped at its rim), so
        the part is inside out and cannot be printed as it is.
    """

    V: np.ndarray
    F: np.ndarray
    n_surface: int
    direction: np.ndarray
    overhang_area: float
    base_loops: int
    fan_caps: int
    watertight: bool
    volume: float = 0.0


def boundary_loops(F: np.ndarray) -> list[np.ndarray]:
    """Boundary loops of a triangle patch, each following its half-edges (a -> b).

    Parameters
    ----------
    F : (m, 3) int64

    Returns
    -------
    list of (k,) int64
        Vertex loops (closed implicitly). A vertex where two loops touch is
        visited once per loop.
    """
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    n = int(F.max()) + 1 if len(F) else 0
    key = he[:, 0] * n + he[:, 1]
    rev = he[:, 1] * n + he[:, 0]
    bnd = he[~np.isin(key, rev)]
    out_of: dict[int, list[int]] = {}
    for a, b in bnd.tolist():
        out_of.setdefault(a, []).append(b)
    loops = []
    while out_of:
        start = next(iter(out_of))
        loop = [start]
        v = start
        while True:
            nxt = out_of[v].pop()
            if not out_of[v]:
                del out_of[v]
            if nxt == start:
                break
            loop.append(nxt)
            v = nxt
            if v not in out_of:  # open chain (non-manifold input): stop here
                break
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def cap_loop(V: np.ndarray, loop: np.ndarray, d: np.ndarray, fan: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """Triangulate one boundary loop in the plane orthogonal to d.

    Returns
    -------
    tris : (t, 3) int64
        Indices into V (and, for a fan, ``len(V)`` for the added centre).
        Oriented so that the loop edges (a -> b) appear as (b -> a).
    centre : (3,) float64 or None
        The added vertex of a fan cap.
    """
    from shapely import Polygon, constrained_delaunay_triangles

    uv = V[loop] @ projection_frame(d).T
    a2 = float(np.sum(uv[:, 0] * np.roll(uv[:, 1], -1) - np.roll(uv[:, 0], -1) * uv[:, 1]))
    sign = 1.0 if a2 > 0 else -1.0  # orientation of the loop in the plane
    if len(loop) >= 3 and not fan:
        poly = Polygon(uv)
        if poly.is_valid and poly.area > 0:
            pts = {tuple(p): i for i, p in enumerate(map(tuple, uv))}
            tris = []
            ok = True
            for t in constrained_delaunay_triangles(poly).geoms:
                c = np.asarray(t.exterior.coords)[:3]
                try:
                    ids = [pts[tuple(p)] for p in map(tuple, c)]
                except KeyError:
                    ok = False
                    break
                ta = (c[1, 0] - c[0, 0]) * (c[2, 1] - c[0, 1]) - (c[1, 1] - c[0, 1]) * (c[2, 0] - c[0, 0])
                # the cap runs against the loop: opposite orientation to it
                tris.append(ids if ta * sign < 0 else ids[::-1])
            if ok and tris:
                return loop[np.array(tris, dtype=np.int64)], None
    # fan around the centroid: b -> a -> centre for each loop edge a -> b
    centre = len(V)
    a, b = loop, np.roll(loop, -1)
    return np.stack([b, a, np.full(len(loop), centre)], 1), V[loop].mean(0)


def overhang_area(V: np.ndarray, F: np.ndarray, d: np.ndarray, cos_hang: float, plate_tol: float) -> float:
    """Area of faces overhanging more than allowed and not on the build plate."""
    N, A = face_normals_areas(V, F)
    h = V @ d
    on_plate = (h[F] <= h.min() + plate_tol).all(axis=1)
    return float(A[(N @ d < -cos_hang) & ~on_plate].sum())


def best_single_orientation(V: np.ndarray, F: np.ndarray, cos_hang: float, plate_tol: float,
                            directions: np.ndarray) -> tuple[np.ndarray, float]:
    """The print direction among ``directions`` with the least support area for the whole model."""
    best, area = directions[0], np.inf
    for d in directions:
        a = overhang_area(V, F, d, cos_hang, plate_tol)
        if a < area:
            best, area = d, a
    return best, area


def print_part(V: np.ndarray, F: np.ndarray, d: np.ndarray, cos_hang: float, plate_tol: float) -> PrintPart:
    """Close one segment (V, F) with planar base caps and measure its support area.

    Caps are constrained Delaunay triangulations of the loops where that
    closes the part; if the result is not watertight (a loop whose
    projection touches itself), every loop is capped with a fan instead.
    """
    part = _close(V, F, d, cos_hang, plate_tol, fan=False)
    if not part.watertight:
        fan = _close(V, F, d, cos_hang, plate_tol, fan=True)
        if fan.watertight:
            return fan
    return part


def _close(V, F, d, cos_hang, plate_tol, fan: bool) -> PrintPart:
    used = np.unique(F)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    P = V[used].copy()
    Fl = remap[F]
    caps: list[np.ndarray] = []
    extra: list[np.ndarray] = []
    fans = 0
    loops = boundary_loops(Fl)
    for loop in loops:
        tris, centre = cap_loop(P, loop, d, fan)
        if centre is not None:
            fans += 1
            idx = len(P) + len(extra)
            tris = np.where(tris == len(P), idx, tris)
            extra.append(centre)
        caps.append(tris)
    Vp = np.concatenate([P, np.array(extra).reshape(-1, 3)]) if extra else P
    Fp = np.concatenate([Fl] + caps) if caps else Fl
    he = np.concatenate([Fp[:, [0, 1]], Fp[:, [1, 2]], Fp[:, [2, 0]]])
    n = len(Vp)
    key, rev = he[:, 0] * n + he[:, 1], he[:, 1] * n + he[:, 0]
    _, cnt = np.unique(key, return_counts=True)
    watertight = bool(np.all(cnt == 1) and np.isin(rev, key).all())
    a, b, c = Vp[Fp[:, 0]], Vp[Fp[:, 1]], Vp[Fp[:, 2]]
    volume = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
    return PrintPart(Vp, Fp, len(Fl), np.asarray(d, dtype=np.float64), overhang_area(Vp, Fp, d, cos_hang, plate_tol),
                     len(loops), fans, watertight, volume)
