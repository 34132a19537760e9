"""Residual remeshing (Herholz et al. 2015, Sec. 6.4).

Where faces of a segment still have d . n < 0 after deformation, the segment
is projected along d, the violating triangles (grown by one ring, more if
needed, so the hole boundary projects to a simple polygon) are deleted, and
each hole is triangulated in the plane by a constrained Delaunay
triangulation of its boundary polygon. The new triangles use only the hole's
boundary vertices, so their heights are those vertices' heights (the linear
interpolation of the boundary) and no new vertex is needed; every new
triangle is counter-clockwise in the plane, hence d . n > 0 when lifted.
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
            fill = np.array(out, dtype=np.int64)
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
