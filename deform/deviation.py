"""Distances between the input and the deformed surface (Sec. 6, 8.4)."""

from __future__ import annotations

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from segment.parallel import in_worker, serial_twin


def surface_samples(V: np.ndarray, F: np.ndarray, levels: int = 2) -> np.ndarray:
    """Deterministic surface samples: every vertex plus a regular barycentric
    grid of ``levels`` subdivisions inside every face.

    Returns
    -------
    (k, 3) float64
    """
    pts = [V[np.unique(F)]]
    n = levels + 1
    for i in range(n + 1):
        for j in range(n + 1 - i):
            k = n - i - j
            if (i, j, k).count(0) >= 2:
                continue  # corners are the vertices
            w = np.array([i, j, k], dtype=np.float64) / n
            pts.append(w[0] * V[F[:, 0]] + w[1] * V[F[:, 1]] + w[2] * V[F[:, 2]])
    return np.concatenate(pts)


def point_triangle_distance(P: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance from each point to its triangle (Ericson's
    closest-point regions, vectorized).

    Parameters
    ----------
    P, A, B, C : (k, 3) float64
        Points and the corners of the triangle each is measured against.

    Returns
    -------
    (k,) float64
    """
    ab, ac, ap = B - A, C - A, P - A
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp, cp = P - B, P - C
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v_in, w_in = vb / denom, vc / denom
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    Q = A + v_in[:, None] * ab + w_in[:, None] * ac  # interior
    regions = [
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), A + t_ab[:, None] * ab),  # edge AB
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), A + t_ac[:, None] * ac),  # edge AC
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), B + t_bc[:, None] * (C - B)),  # edge BC
        ((d6 >= 0) & (d5 <= d6), C),  # vertex C
        ((d3 >= 0) & (d4 <= d3), B),  # vertex B
        ((d1 <= 0) & (d2 <= 0), A),  # vertex A
    ]
    for mask, R in regions:  # later regions take precedence, vertices last
        Q = np.where(mask[:, None], R, Q)
    Q = np.where(np.isfinite(Q), Q, A)  # degenerate triangles: their first corner
    return np.linalg.norm(P - Q, axis=1)


@nb.njit(cache=True, inline="always")
def _closest_sq(P, V, i, f0, f1, f2):
    """Squared distance from point P[i] to triangle (V[f0], V[f1], V[f2]): Ericson's
    regions, as :func:`point_triangle_distance`, in scalars (no temporaries);
    a degenerate triangle gives the distance to its first corner."""
    px, py, pz = P[i, 0], P[i, 1], P[i, 2]
    ax, ay, az = V[f0, 0], V[f0, 1], V[f0, 2]
    abx, aby, abz = V[f1, 0] - ax, V[f1, 1] - ay, V[f1, 2] - az
    acx, acy, acz = V[f2, 0] - ax, V[f2, 1] - ay, V[f2, 2] - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    # P - B = AP - AB, P - C = AP - AC
    d3 = d1 - (abx * abx + aby * aby + abz * abz)
    ab_ac = abx * acx + aby * acy + abz * acz
    d4 = d2 - ab_ac
    d5 = d1 - ab_ac
    d6 = d2 - (acx * acx + acy * acy + acz * acz)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    # (s, t): the closest point is A + s AB + t AC
    if d1 <= 0 and d2 <= 0:
        s, t = 0.0, 0.0
    elif d3 >= 0 and d4 <= d3:
        s, t = 1.0, 0.0
    elif d6 >= 0 and d5 <= d6:
        s, t = 0.0, 1.0
    elif va <= 0 and d4 - d3 >= 0 and d5 - d6 >= 0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        s, t = 1.0 - w, w
    elif vb <= 0 and d2 >= 0 and d6 <= 0:
        s, t = 0.0, d2 / (d2 - d6)
    elif vc <= 0 and d1 >= 0 and d3 <= 0:
        s, t = d1 / (d1 - d3), 0.0
    else:
        den = va + vb + vc
        s, t = vb / den, vc / den
    if not (np.isfinite(s) and np.isfinite(t)):
        s, t = 0.0, 0.0
    rx = apx - s * abx - t * acx
    ry = apy - s * aby - t * acy
    rz = apz - s * abz - t * acz
    return rx * rx + ry * ry + rz * rz


def _nearest_py(P, V, F, cand):
    """Distance from each point P[i] to the nearest of its candidate faces ``cand[i]``."""
    out = np.empty(P.shape[0])
    for i in nb.prange(P.shape[0]):
        best = np.inf
        for c in range(cand.shape[1]):
            f = cand[i, c]
            best = min(best, _closest_sq(P, V, i, F[f, 0], F[f, 1], F[f, 2]))
        out[i] = np.sqrt(best)
    return out


_nearest = nb.njit(cache=True, parallel=True)(_nearest_py)
_nearest_serial = serial_twin(_nearest)

#: Below this many query points, threads cost more than they save (the
#: residual remeshing checks every small fill this way).
PARALLEL_MIN = 20_000


class SurfaceDistance:
    """Distances to a fixed surface (V, F), its sample tree built once.

    Candidate triangles of a query point are those owning the ``k`` surface
    samples nearest to it (:func:`surface_samples` grid, corners included);
    the exact point-triangle distance to each candidate is taken and the
    smallest kept. The result is never below the true distance and at most
    the distance to the nearest sample, so a deviation measured with it is
    never understated.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    levels : int
        Barycentric subdivisions of the samples per face.
    k : int
        Nearest samples whose faces are candidates.
    """

    def __init__(self, V: np.ndarray, F: np.ndarray, levels: int = 2, k: int = 8) -> None:
        S, self._owner = _samples_with_faces(V, F, levels)
        self._k = min(k, len(S))
        # sliding midpoint: builds 2x faster
        self._tree = cKDTree(S, balanced_tree=False)
        self._V = np.ascontiguousarray(V, dtype=np.float64)
        self._F = np.ascontiguousarray(F, dtype=np.int64)

    def __call__(self, P: np.ndarray) -> np.ndarray:
        """(p,) float64 distance from each point of P (p, 3) to the surface (an upper bound, see above)."""
        if len(P) == 0:
            return np.zeros(0)
        big = len(P) >= PARALLEL_MIN and not in_worker()
        _, idx = self._tree.query(P, k=self._k, workers=-1 if big else 1)
        cand = self._owner[idx.reshape(len(P), self._k)]
        return (_nearest if big else _nearest_serial)(np.ascontiguousarray(P, dtype=np.float64), self._V, self._F,
                                                      cand)


def distances_to_surface(P: np.ndarray, V: np.ndarray, F: np.ndarray, levels: int = 2, k: int = 8) -> np.ndarray:
    """Distance from each point P (p, 3) to the surface (V, F) as an upper bound
    (:class:`SurfaceDistance`); (p,) float64."""
    return SurfaceDistance(V, F, levels, k)(P)


def farthest_sample(Va: np.ndarray, Fa: np.ndarray, to: SurfaceDistance, bound: np.ndarray,
                    levels: int = 2, first: int = 4096) -> tuple[float, np.ndarray]:
    """The largest distance from the samples of (Va, Fa) (:func:`surface_samples`)
    to a surface, and where it is, skipping faces that cannot hold it.

    ``bound[f]`` bounds the distance of every sample of face f: for a face the
    other surface holds with its corners moved, the largest corner move (the
    other surface has the same sample at the moved face's same barycentric
    point, and :class:`SurfaceDistance` is at most the distance to the
    nearest sample); ``inf`` for faces it does not hold. Faces are measured
    in decreasing bound, in batches that double, until every face left has
    a bound below the largest distance found: the result is the maximum over
    all samples, as measuring every face would give it.

    Parameters
    ----------
    Va : (n, 3) float64
    Fa : (m, 3) int64
    to : SurfaceDistance
        The other surface.
    bound : (m,) float64
    levels : int
    first : int
        Faces in the first batch (besides those of infinite bound).

    Returns
    -------
    distance : float
    point : (3,) float64
    """
    order = np.argsort(-bound, kind="stable")
    best, point = 0.0, Va[Fa[0, 0]] if len(Fa) else np.zeros(3)
    start, size = 0, max(first, int(np.isinf(bound).sum()))
    while start < len(order):
        batch = order[start : start + size]
        batch = batch[bound[batch] > best * (1.0 + 1e-9)]
        if len(batch) == 0:
            break
        P = surface_samples(Va, Fa[batch], levels)
        d = to(P)
        i = int(np.argmax(d))
        if d[i] > best:
            best, point = float(d[i]), P[i]
        start, size = start + size, 2 * size
    return best, point


def _samples_with_faces(V: np.ndarray, F: np.ndarray, levels: int) -> tuple[np.ndarray, np.ndarray]:
    """Barycentric grid samples of every face (corners included) and their face."""
    n = levels + 1
    pts, owner = [], []
    faces = np.arange(len(F))
    for i in range(n + 1):
        for j in range(n + 1 - i):
            w = np.array([i, j, n - i - j], dtype=np.float64) / n
            pts.append(w[0] * V[F[:, 0]] + w[1] * V[F[:, 1]] + w[2] * V[F[:, 2]])
            owner.append(faces)
    return np.concatenate(pts), np.concatenate(owner)
