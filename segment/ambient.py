"""Ambient occlusion per face, for seams hidden in cavities (after Filoscia et al.).

Accessibility a_f in [0, 1] is the fraction of cosine-distributed rays from a
face's centroid over its outer hemisphere that escape the mesh. Seams in
folds and cavities (small a) are less visible; with ``seam_cost="hidden"``
each seam edge's cost is its length times (mean accessibility of its two
faces) ** power, so the optimizer prefers to cut there.

Rays are traced against a bounding volume hierarchy built here (median
splits, leaves of up to 4 triangles) in numba, parallel over rays; no
per-ray Python.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from segment.geometry import face_normals_areas

LEAF = 4


@nb.njit(cache=True)
def _build_bvh(lo, hi, cent):
    m = cent.shape[0]
    order = np.arange(m)
    cap = 2 * m + 1
    nlo = np.empty((cap, 3))
    nhi = np.empty((cap, 3))
    left = np.full(cap, -1, dtype=np.int64)
    start = np.zeros(cap, dtype=np.int64)
    count = np.zeros(cap, dtype=np.int64)
    stack_node = np.empty(cap, dtype=np.int64)
    stack_a = np.empty(cap, dtype=np.int64)
    stack_b = np.empty(cap, dtype=np.int64)
    n_nodes = 1
    sp = 0
    stack_node[0], stack_a[0], stack_b[0] = 0, 0, m
    sp = 1
    while sp > 0:
        sp -= 1
        node, a, b = stack_node[sp], stack_a[sp], stack_b[sp]
        for k in range(3):
            mn, mx = np.inf, -np.inf
            for i in range(a, b):
                t = order[i]
                mn = min(mn, lo[t, k])
                mx = max(mx, hi[t, k])
            nlo[node, k], nhi[node, k] = mn, mx
        if b - a <= LEAF:
            start[node], count[node] = a, b - a
            continue
        # split on the widest centroid axis at the median
        axis, width = 0, -1.0
        for k in range(3):
            mn, mx = np.inf, -np.inf
            for i in range(a, b):
                c = cent[order[i], k]
                mn = min(mn, c)
                mx = max(mx, c)
            if mx - mn > width:
                width, axis = mx - mn, k
        sub = order[a:b]
        keys = cent[sub, axis]
        o = np.argsort(keys)
        order[a:b] = sub[o]
        mid = (a + b) // 2
        l, r = n_nodes, n_nodes + 1
        n_nodes += 2
        left[node] = l
        stack_node[sp], stack_a[sp], stack_b[sp] = l, a, mid
        sp += 1
        stack_node[sp], stack_a[sp], stack_b[sp] = r, mid, b
        sp += 1
    return nlo[:n_nodes], nhi[:n_nodes], left[:n_nodes], start[:n_nodes], count[:n_nodes], order


@nb.njit(parallel=True, cache=True)
def _any_hit(O, D, tmin, tmax, enter_only, V0, E1, E2, nlo, nhi, left, start, count, order):
    k = O.shape[0]
    out = np.zeros(k, dtype=np.bool_)
    for r in nb.prange(k):
        ox, oy, oz = O[r, 0], O[r, 1], O[r, 2]
        dx, dy, dz = D[r, 0], D[r, 1], D[r, 2]
        ix = 1.0 / dx if dx != 0 else 1e300
        iy = 1.0 / dy if dy != 0 else 1e300
        iz = 1.0 / dz if dz != 0 else 1e300
        stack = np.empty(64, dtype=np.int64)
        sp = 1
        stack[0] = 0
        hit = False
        while sp > 0 and not hit:
            sp -= 1
            n = stack[sp]
            t0 = (nlo[n, 0] - ox) * ix
            t1 = (nhi[n, 0] - ox) * ix
            bmin, bmax = min(t0, t1), max(t0, t1)
            t0 = (nlo[n, 1] - oy) * iy
            t1 = (nhi[n, 1] - oy) * iy
            bmin, bmax = max(bmin, min(t0, t1)), min(bmax, max(t0, t1))
            t0 = (nlo[n, 2] - oz) * iz
            t1 = (nhi[n, 2] - oz) * iz
            bmin, bmax = max(bmin, min(t0, t1)), min(bmax, max(t0, t1))
            if bmax < max(bmin, 0.0) or bmin > tmax:
                continue
            if left[n] < 0:
                for i in range(start[n], start[n] + count[n]):
                    t = order[i]
                    # Moeller-Trumbore
                    px = dy * E2[t, 2] - dz * E2[t, 1]
                    py = dz * E2[t, 0] - dx * E2[t, 2]
                    pz = dx * E2[t, 1] - dy * E2[t, 0]
                    det = E1[t, 0] * px + E1[t, 1] * py + E1[t, 2] * pz
                    if abs(det) < 1e-300:
                        continue
                    inv = 1.0 / det
                    sx, sy, sz = ox - V0[t, 0], oy - V0[t, 1], oz - V0[t, 2]
                    u = (sx * px + sy * py + sz * pz) * inv
                    if u < 0.0 or u > 1.0:
                        continue
                    qx = sy * E1[t, 2] - sz * E1[t, 1]
                    qy = sz * E1[t, 0] - sx * E1[t, 2]
                    qz = sx * E1[t, 1] - sy * E1[t, 0]
                    v = (dx * qx + dy * qy + dz * qz) * inv
                    if v < 0.0 or u + v > 1.0:
                        continue
                    tt = (E2[t, 0] * qx + E2[t, 1] * qy + E2[t, 2] * qz) * inv
                    if tmin < tt <= tmax:
                        if enter_only:
                            # outward normal E1 x E2 against the ray: entering (d . n < -0.01 |n|)
                            nx = E1[t, 1] * E2[t, 2] - E1[t, 2] * E2[t, 1]
                            ny = E1[t, 2] * E2[t, 0] - E1[t, 0] * E2[t, 2]
                            nz = E1[t, 0] * E2[t, 1] - E1[t, 1] * E2[t, 0]
                            nn = np.sqrt(nx * nx + ny * ny + nz * nz)
                            if dx * nx + dy * ny + dz * nz >= -0.01 * nn:
                                continue
                        hit = True
                        break
            else:
                if sp + 2 <= 64:
                    stack[sp] = left[n]
                    stack[sp + 1] = left[n] + 1
                    sp += 2
        out[r] = hit
    return out


class RayCaster:
    """Any-hit ray queries against a triangle mesh (BVH built once).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    """

    def __init__(self, V: np.ndarray, F: np.ndarray):
        T = V[F]
        self.V0 = np.ascontiguousarray(T[:, 0])
        self.E1 = np.ascontiguousarray(T[:, 1] - T[:, 0])
        self.E2 = np.ascontiguousarray(T[:, 2] - T[:, 0])
        self.bvh = _build_bvh(T.min(1), T.max(1), T.mean(1))

    def any_hit(
        self,
        origins: np.ndarray,
        directions: np.ndarray,
        tmax: float = np.inf,
        tmin: float = 0.0,
        enter_only: bool = False,
    ) -> np.ndarray:
        """(k,) bool: whether each ray origin + t direction hits a triangle at tmin < t <= tmax.

        With ``enter_only`` only hits of triangles facing against the ray
        (d . n < -0.01 for the unit outward normal) count.
        """
        return _any_hit(
            np.ascontiguousarray(origins, dtype=np.float64),
            np.ascontiguousarray(directions, dtype=np.float64),
            float(tmin),
            float(tmax),
            bool(enter_only),
            self.V0,
            self.E1,
            self.E2,
            *self.bvh,
        )


def accessibility(
    V: np.ndarray, F: np.ndarray, rays: int = 32, rng: np.random.Generator | None = None, offset: float = 1e-5
) -> np.ndarray:
    """Per-face accessibility (1 - ambient occlusion): (m,) float64 in [0, 1].

    Parameters
    ----------
    V : (n, 3) float64
        Unit-cube vertices.
    F : (m, 3) int64
        Outward-oriented triangles.
    rays : int
        Cosine-weighted rays per face.
    rng : numpy.random.Generator, optional
        Seeded sampling (default seed 0).
    offset : float
        Ray origins are lifted by this along the face normal.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    N, A = face_normals_areas(V, F)
    m = len(F)
    C = V[F].mean(1) + offset * N
    # cosine-weighted local directions, one random rotation about the normal per face
    u1 = rng.random((m, rays))
    u2 = rng.random((m, rays))
    r, phi = np.sqrt(u1), 2 * np.pi * u2
    lx, ly, lz = r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(0.0, 1 - u1))
    a = np.where(np.abs(N[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]]))
    t1 = np.cross(N, a)
    t1 /= np.maximum(np.linalg.norm(t1, axis=1, keepdims=True), 1e-300)
    t2 = np.cross(N, t1)
    D = lx[..., None] * t1[:, None] + ly[..., None] * t2[:, None] + lz[..., None] * N[:, None]
    O = np.repeat(C, rays, axis=0)
    hit = RayCaster(V, F).any_hit(O, D.reshape(-1, 3)).reshape(m, rays)
    acc = 1.0 - hit.mean(1)
    acc[A <= 0] = 1.0
    return acc
