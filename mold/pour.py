"""Pour orientation of a mold: where the resin goes in and where air is trapped.

Not in Herholz et al. 2015; the rule follows Metamolds (Alderighi et al.
2018): the mold is filled from the cast's highest point, and every other
local maximum of the cast's height traps air unless it is vented. A local
maximum counts when its topological persistence (how far the height falls
before its region of the surface joins a higher one, 0-dimensional
persistence of the superlevel sets on the vertex graph) exceeds a
threshold, so that noise makes no vents. The orientation chosen by default
has the fewest such maxima over all bodies; ties go to the shortest sprue
(the mold's extent above the cast's highest point).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from segment.directions import fibonacci_sphere

#: Meshes with more vertices compare orientations on a clustered proxy
#: (:func:`proxy`) of cells no larger than half the persistence threshold and
#: no smaller than the longest side over ``PROXY_CELLS``.
PROXY_VERTICES, PROXY_CELLS = 20_000, 64


@dataclass(frozen=True)
class Maxima:
    """The persistent local maxima of a cast's height along an up direction.

    Attributes
    ----------
    tops : (b,) int64
        Each body's highest vertex (where its sprue enters).
    vents : (k,) int64
        The other maxima whose persistence exceeds the threshold: air traps.
    persistence : (k,) float64
        Their persistence, input units.
    """

    tops: np.ndarray
    vents: np.ndarray
    persistence: np.ndarray


@dataclass(frozen=True)
class PourChoice:
    """The chosen pour orientation.

    Attributes
    ----------
    up : (3,) float64
        Unit vector pointing up while the mold is filled.
    maxima : Maxima
    sprue_length : float
        Sum over bodies of the mold's extent above the cast's top along ``up``,
        input units.
    candidates : int
        Orientations compared.
    """

    up: np.ndarray
    maxima: Maxima
    sprue_length: float
    candidates: int


def vertex_adjacency(n: int, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CSR adjacency of the vertex graph: (n+1,) indptr and neighbour ids, int64
    (each edge once per direction)."""
    a = np.concatenate([F[:, 0], F[:, 1], F[:, 2]]).astype(np.int64)
    b = np.concatenate([F[:, 1], F[:, 2], F[:, 0]]).astype(np.int64)
    key = np.sort(np.concatenate([a * n + b, b * n + a]))
    key = key[np.concatenate([[True], key[1:] != key[:-1]])]
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.add.at(indptr, key // n + 1, 1)
    return np.cumsum(indptr), key % n


def proxy(V: np.ndarray, F: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices clustered on a grid of ``cell``: (n,) cluster of every vertex and
    the (e, 2) edges between clusters. A coarse graph on which the maxima that
    persist over a few cells are the same as on the mesh."""
    g = np.floor((V - V.min(0)) / cell).astype(np.int64)
    key = (g[:, 0] * (g[:, 1].max() + 1) + g[:, 1]) * (g[:, 2].max() + 1) + g[:, 2]
    _, cluster = np.unique(key, return_inverse=True)
    E = cluster[np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])]
    E = E[E[:, 0] != E[:, 1]]
    return cluster, E


@nb.njit(cache=True)
def _persistence(order, h, indptr, adj):  # pragma: no cover - numba
    """Union-find sweep from the top down: per vertex, the persistence of the
    maximum it is (inf for the highest of a component, -1 if not a maximum)."""
    n = h.shape[0]
    parent = np.full(n, -1, dtype=np.int64)
    top = np.empty(n, dtype=np.int64)  # highest vertex of each root's component
    pers = np.full(n, -1.0)
    for v in order:
        parent[v] = v
        top[v] = v
        pers[v] = np.inf
        for q in range(indptr[v], indptr[v + 1]):
            u = adj[q]
            if parent[u] < 0:
                continue
            ru = u
            while parent[ru] != ru:
                ru = parent[ru]
            rv = v
            while parent[rv] != rv:
                rv = parent[rv]
            # path compression
            w = u
            while parent[w] != ru:
                nxt = parent[w]
                parent[w] = ru
                w = nxt
            if ru == rv:
                continue
            a, b = top[ru], top[rv]
            hi, lo = (ru, rv) if h[a] > h[b] or (h[a] == h[b] and a < b) else (rv, ru)
            dying = top[lo]
            if dying != v:
                pers[dying] = h[dying] - h[v]
            else:
                pers[v] = -1.0  # v only extends a higher component: no maximum
            parent[lo] = hi
    return pers


def persistent_maxima(V: np.ndarray, F: np.ndarray, up: np.ndarray, min_persistence: float,
                      adjacency: tuple[np.ndarray, np.ndarray] | None = None) -> Maxima:
    """Local maxima of the height ``V @ up`` on the vertex graph, with their persistence.

    Parameters
    ----------
    V : (n, 3) float64
        Cast vertices, input units.
    F : (m, 3) int64
    up : (3,) float64
        Unit up direction.
    min_persistence : float
        Maxima that do not persist further than this are noise, input units.
    adjacency : tuple, optional
        :func:`vertex_adjacency` of (len(V), F), when computed already.

    Returns
    -------
    Maxima
    """
    h = V @ up
    indptr, adj = adjacency if adjacency is not None else vertex_adjacency(len(V), F)
    used = np.zeros(len(V), dtype=bool)
    used[F.ravel()] = True
    order = np.argsort(-h, kind="stable")
    order = order[used[order]]
    pers = _persistence(order, h, indptr, adj)
    tops = np.flatnonzero(np.isinf(pers))
    vents = np.flatnonzero(np.isfinite(pers) & (pers > min_persistence))
    vents = vents[np.argsort(-pers[vents], kind="stable")]
    return Maxima(tops[np.argsort(-h[tops], kind="stable")], vents, pers[vents])


def choose_pour(V: np.ndarray, F: np.ndarray, mold_V: np.ndarray, min_persistence: float,
                up: np.ndarray | None = None, candidates: int = 96, seed: int = 0) -> PourChoice:
    """The pour orientation with the fewest air traps, then the shortest sprue.

    Parameters
    ----------
    V : (n, 3) float64
        Cast vertices, input units.
    F : (m, 3) int64
    mold_V : (k, 3) float64
        Vertices of the mold's pieces (the sprue runs to their top).
    min_persistence : float
        Input units.
    up : (3,) float64, optional
        A fixed orientation (the user's ``pour_direction``): only it is evaluated.
    candidates : int
        Directions of a Fibonacci sphere compared, plus the six axis directions.
    seed : int
        Seeds the sphere's rotation.

    Returns
    -------
    PourChoice
    """
    if up is not None:
        U = np.asarray(up, dtype=np.float64)[None] / np.linalg.norm(up)
    else:
        sphere = fibonacci_sphere(candidates, np.random.default_rng(seed))
        U = np.concatenate([np.vstack([np.eye(3), -np.eye(3)]), sphere])
    # orientations compared on a coarse proxy when the mesh is large
    P, Q, adjacency = V, F, None
    if len(U) > 1 and len(V) > PROXY_VERTICES:
        cell = max(0.5 * min_persistence, float(np.ptp(V, axis=0).max()) / PROXY_CELLS)
        cluster, E = proxy(V, F, cell)
        k = int(cluster.max()) + 1
        P = np.zeros((k, 3))
        np.add.at(P, cluster, V)
        P /= np.bincount(cluster, minlength=k)[:, None]
        Q = np.column_stack([E, E[:, 1]])  # degenerate faces carry the edges
    adjacency = vertex_adjacency(len(P), Q)
    best: tuple | None = None
    for u in U:
        mx = persistent_maxima(P, Q, u, min_persistence, adjacency)
        length = _sprue_length(mold_V, P, mx.tops, u)
        key = (len(mx.vents), round(length, 9))
        if best is None or key < best[0]:
            best = (key, u, mx, length)
    assert best is not None
    u = best[1].copy()
    if P is not V:  # the chosen orientation's maxima on the mesh itself
        mx = persistent_maxima(V, F, u, min_persistence)
        return PourChoice(u, mx, _sprue_length(mold_V, V, mx.tops, u), len(U))
    return PourChoice(u, best[2], best[3], len(U))


def _sprue_length(mold_V: np.ndarray, V: np.ndarray, tops: np.ndarray, u: np.ndarray) -> float:
    """Sum over the tops of the mold's extent above them along u."""
    top = float((mold_V @ u).max()) if len(mold_V) else 0.0
    return float((top - V[tops] @ u).sum())
