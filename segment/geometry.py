"""Mesh primitives shared by every stage: normals, areas, the face graph, tolerances.

All functions are pure and work on ``V: (n, 3) float64`` and ``F: (m, 3) int64``.
Tolerances live here (``Tolerances``) and are relative to the mesh scale; the
pipeline runs on the unit-cube-normalised mesh (Herholz et al. 2015, Sec. 8.1),
so absolute values below are in unit-cube units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class Tolerances:
    """Numerical tolerances, in unit-cube units (the mesh fits in [0, 1]^3).

    Attributes
    ----------
    front_dot : float
        A face is front-facing for direction d when ``d . n >= -front_dot``
        (unit normals). Default 1e-9: only round-off is forgiven.
    overlap_area : float
        Two projected triangles overlap when a strictly positive-area
        intersection exists; orientation tests smaller than this (squared
        length units) count as zero. Default 1e-14.
    degenerate_area : float
        Faces with area below this are degenerate (dropped on load, masked in
        the algorithms). Default 1e-14.
    """

    front_dot: float = 1e-9
    overlap_area: float = 1e-14
    degenerate_area: float = 1e-14


TOL = Tolerances()


def face_normals_areas(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals and face areas.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Counter-clockwise triangles (outward normals by the right-hand rule).

    Returns
    -------
    N : (m, 3) float64
        Unit normals; rows of degenerate faces are zero (never NaN).
    A : (m,) float64
        Triangle areas.
    """
    c = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    norm = np.linalg.norm(c, axis=1)
    A = 0.5 * norm
    N = np.zeros_like(c)
    ok = norm > 0
    N[ok] = c[ok] / norm[ok, None]
    return N, A


@dataclass(frozen=True)
class FaceGraph:
    """Edge topology of a triangle mesh and its dual (face) graph.

    Attributes
    ----------
    edges : (k, 2) int64
        Unique undirected mesh edges, ``edges[:, 0] < edges[:, 1]``.
    face_edges : (m, 3) int64
        ``face_edges[f, i]`` is the edge from corner i to corner (i + 1) % 3
        of face f, as an index into ``edges``.
    edge_faces : (k, 2) int64
        The two faces of each interior manifold edge; ``-1`` in column 1 for
        boundary edges. Non-manifold edges (3+ faces) keep two of their faces
        and are flagged in ``nonmanifold``.
    interior : (k,) bool
        Edges with exactly two incident faces (the dual-graph edges).
    nonmanifold : (k,) bool
        Edges with more than two incident faces.
    dual_i, dual_j : (e,) int64
        Face pairs joined by an interior edge (one row per interior edge).
    dual_edge : (e,) int64
        The mesh edge of each dual edge, index into ``edges``.
    """

    edges: np.ndarray
    face_edges: np.ndarray
    edge_faces: np.ndarray
    interior: np.ndarray
    nonmanifold: np.ndarray
    dual_i: np.ndarray
    dual_j: np.ndarray
    dual_edge: np.ndarray

    @property
    def n_faces(self) -> int:
        return int(self.face_edges.shape[0])

    def adjacency(self, mask: np.ndarray | None = None) -> sp.csr_matrix:
        """Symmetric face adjacency over interior edges, optionally restricted.

        Parameters
        ----------
        mask : (e,) bool, optional
            Keep only the dual edges where ``mask`` is true.

        Returns
        -------
        (m, m) scipy.sparse.csr_matrix of int8
        """
        i, j = self.dual_i, self.dual_j
        if mask is not None:
            i, j = i[mask], j[mask]
        m = self.n_faces
        data = np.ones(2 * len(i), dtype=np.int8)
        return sp.csr_matrix(
            (data, (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(m, m)
        )


def face_graph(F: np.ndarray) -> FaceGraph:
    """Build the edge topology and face adjacency from index arrays only.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    FaceGraph
    """
    m = len(F)
    F = np.asarray(F, dtype=np.int64)
    a = F.reshape(-1)
    b = np.roll(F, -1, axis=1).reshape(-1)  # half-edge 3f + i runs from corner i to i + 1
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    n = int(F.max()) + 1 if m else 1
    key = lo * n + hi  # one int64 per undirected edge: sorting it is ~10x faster than unique(axis=0)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    start = np.ones(len(ks), dtype=bool)
    start[1:] = ks[1:] != ks[:-1]
    first = np.flatnonzero(start)  # first half-edge of each edge, in sorted order
    inv = np.empty(3 * m, dtype=np.int64)
    inv[order] = np.cumsum(start) - 1
    edges = np.stack([lo[order[first]], hi[order[first]]], axis=1)
    counts = np.diff(np.append(first, 3 * m))
    face_of_he = np.repeat(np.arange(m, dtype=np.int64), 3)
    ef = np.full((len(edges), 2), -1, dtype=np.int64)
    ef[:, 0] = face_of_he[order[first]]
    has2 = counts >= 2
    ef[has2, 1] = face_of_he[order[first[has2] + 1]]
    interior = counts == 2
    dual_edge = np.flatnonzero(interior)
    return FaceGraph(
        edges=edges.astype(np.int64),
        face_edges=inv.reshape(m, 3).astype(np.int64),
        edge_faces=ef,
        interior=interior,
        nonmanifold=counts > 2,
        dual_i=ef[dual_edge, 0],
        dual_j=ef[dual_edge, 1],
        dual_edge=dual_edge.astype(np.int64),
    )


@dataclass(frozen=True)
class FaceNeighbours:
    """Face across each edge of each face, as (m, 3) tables.

    Attributes
    ----------
    across : (m, 3) int32
        ``across[f, i]`` is the face sharing the edge from corner i to corner
        (i + 1) % 3 of f, or -1 where that edge is a boundary or non-manifold
        edge.
    consistent : (m, 3) int32
        As ``across``, and also -1 where the other face runs along the edge
        the same way (inconsistent winding).
    """

    across: np.ndarray
    consistent: np.ndarray


def face_neighbours(F: np.ndarray, g: FaceGraph | None = None) -> FaceNeighbours:
    """Neighbour tables of a mesh (int32: they are read once per direction).

    Parameters
    ----------
    F : (m, 3) int64
    g : FaceGraph, optional
        ``face_graph(F)``, when the caller has it.

    Returns
    -------
    FaceNeighbours
    """
    g = face_graph(F) if g is None else g
    m = len(F)
    ef = g.edge_faces[g.face_edges]  # (m, 3, 2)
    other = np.where(ef[:, :, 0] == np.arange(m)[:, None], ef[:, :, 1], ef[:, :, 0])
    ok = g.interior[g.face_edges]
    o = np.where(ok, other, 0)
    p, q = F, np.roll(F, -1, axis=1)  # our half-edges p -> q
    Fo = F[o]  # (m, 3, 3) corners of each neighbour
    reversed_twin = ((Fo == q[:, :, None]) & (np.roll(Fo, -1, axis=2) == p[:, :, None])).any(axis=2)
    return FaceNeighbours(
        across=np.where(ok, other, -1).astype(np.int32),
        consistent=np.where(ok & reversed_twin, other, -1).astype(np.int32),
    )

def edge_lengths(V: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Lengths of edges.

    Parameters
    ----------
    V : (n, 3) float64
    edges : (k, 2) int64

    Returns
    -------
    (k,) float64
    """
    return np.linalg.norm(V[edges[:, 1]] - V[edges[:, 0]], axis=1)


def along_winding(F: np.ndarray, faces: np.ndarray, E: np.ndarray) -> np.ndarray:
    """(k,) bool: edge ``E[k]`` runs from E[k, 0] to E[k, 1] in face ``faces[k]``'s winding.

    Parameters
    ----------
    F : (m, 3) int64
    faces : (k,) int64
    E : (k, 2) int64
        An edge of each face.
    """
    Ff = F[faces]
    nxt = np.roll(Ff, -1, axis=1)
    return ((Ff == E[:, :1]) & (nxt == E[:, 1:])).any(axis=1)


def winding_edge_vectors(V: np.ndarray, F: np.ndarray, faces: np.ndarray, E: np.ndarray) -> np.ndarray:
    """(k, 3) float64: edge ``E[k]`` as a vector along face ``faces[k]``'s winding."""
    return np.where(along_winding(F, faces, E)[:, None], 1.0, -1.0) * (V[E[:, 1]] - V[E[:, 0]])


def projection_frame(d: np.ndarray) -> np.ndarray:
    """Orthonormal frame ``(u, v)`` of the plane orthogonal to ``d``.

    ``(u, v, d)`` is right-handed, so a triangle whose normal has ``d . n > 0``
    projects counter-clockwise in ``(u, v)`` coordinates.

    Parameters
    ----------
    d : (3,) float64
        Unit direction.

    Returns
    -------
    (2, 3) float64
        Rows ``u`` and ``v``.
    """
    d = np.asarray(d, dtype=np.float64)
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(a, d)
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    return np.stack([u, v])


#: :func:`grow_rings` beyond this many rings searches a CSR of the edges built
#: once (building it costs about as much as this many passes over the edges).
BFS_RINGS = 8


def grow_rings(mask: np.ndarray, i: np.ndarray, j: np.ndarray, rings: int) -> np.ndarray:
    """(m,) bool: ``mask`` grown by ``rings`` rings of the graph with edges (i[k], j[k]).

    Parameters
    ----------
    mask : (m,) bool
    i, j : (k,) int64
        Edge ends (e.g. a face graph's ``dual_i``, ``dual_j``).
    rings : int
    """
    if rings <= BFS_RINGS:  # a pass over the edges per ring
        for _ in range(rings):
            grow = mask.copy()
            grow[j[mask[i]]] = True
            grow[i[mask[j]]] = True
            mask = grow
        return mask
    return _grow_rings(np.asarray(mask, dtype=np.bool_), np.asarray(i, dtype=np.int64),
                       np.asarray(j, dtype=np.int64), int(rings))


@nb.njit(cache=True)
def _grow_rings(mask, i, j, rings):
    """Breadth-first search from ``mask`` to depth ``rings`` over a CSR of the edges
    (a pass per reached face, not per ring over every edge)."""
    out = mask.copy()
    ptr, adj = group_by_key(mask.shape[0], np.concatenate((i, j)), np.concatenate((j, i)))
    front = np.flatnonzero(mask)
    nxt = np.empty(mask.shape[0], dtype=np.int64)
    for _ in range(rings):
        n = 0
        for f in front:
            for q in range(ptr[f], ptr[f + 1]):
                g = adj[q]
                if not out[g]:
                    out[g] = True
                    nxt[n] = g
                    n += 1
        if n == 0:
            break
        front = nxt[:n].copy()
    return out


def connected_components(m: int, i: np.ndarray, j: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of an undirected graph given by edge index arrays.

    Parameters
    ----------
    m : int
        Number of nodes.
    i, j : (e,) int64
        Edge endpoints.

    Returns
    -------
    n_comp : int
    labels : (m,) int64
    """
    from scipy.sparse.csgraph import connected_components as cc

    g = sp.csr_matrix((np.ones(len(i), dtype=np.int8), (i, j)), shape=(m, m))
    n, lab = cc(g, directed=False)
    return int(n), lab.astype(np.int64)


def incidence_csr(i: np.ndarray, j: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Edges incident to each node, as CSR.

    Parameters
    ----------
    i, j : (e,) int64
        Endpoints of each edge.
    n : int
        Nodes.

    Returns
    -------
    indptr : (n + 1,) int64
    edges : (2 e,) int64
        Edge ids; those of node v are ``edges[indptr[v]:indptr[v + 1]]``.
    """
    both = np.concatenate([i, j])
    eid = np.concatenate([np.arange(len(i)), np.arange(len(i))])
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(both, minlength=n), out=indptr[1:])
    return indptr, eid[np.argsort(both, kind="stable")]


@nb.njit(cache=True)
def group_by_key(n, keys, vals):
    """Stable counting sort: the values of each key, as CSR.

    Parameters
    ----------
    n : int
        Number of keys; ``keys`` are in [0, n).
    keys : (k,) int
    vals : (k,) int

    Returns
    -------
    indptr : (n + 1,) int64
    out : (k,) int64
        ``out[indptr[r]:indptr[r + 1]]`` are the values with key r, in their
        order in ``vals``. O(k + n).
    """
    indptr = np.zeros(n + 1, dtype=np.int64)
    for k in keys:
        indptr[k + 1] += 1
    for i in range(n):
        indptr[i + 1] += indptr[i]
    fill = indptr[:-1].copy()
    out = np.empty(keys.shape[0], dtype=np.int64)
    for t in range(keys.shape[0]):
        out[fill[keys[t]]] = vals[t]
        fill[keys[t]] += 1
    return indptr, out


@nb.njit(cache=True)
def bucket_boxes(c0x, c1x, c0y, c1y, valid, nx, ny):
    """Counting sort of boxes into the cells of an ``nx`` x ``ny`` grid.

    Box t covers the cells [c0x[t], c1x[t]] x [c0y[t], c1y[t]] (cell index
    ``cy * nx + cx``); boxes with ``valid[t]`` False cover none.

    Returns
    -------
    start : (nx * ny + 1,) int64
    items : (start[-1],) int64
        The boxes of cell c are ``items[start[c]:start[c + 1]]``, increasing.
    """
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    for t in range(c0x.shape[0]):
        if valid[t]:
            for cy in range(c0y[t], c1y[t] + 1):
                for cx in range(c0x[t], c1x[t] + 1):
                    start[cy * nx + cx + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    items = np.empty(start[-1], dtype=np.int64)
    for t in range(c0x.shape[0]):
        if valid[t]:
            for cy in range(c0y[t], c1y[t] + 1):
                for cx in range(c0x[t], c1x[t] + 1):
                    c = cy * nx + cx
                    items[fill[c]] = t
                    fill[c] += 1
    return start, items
