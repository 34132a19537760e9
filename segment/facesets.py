"""Face sets per fabrication direction (Herholz et al. 2015, Sec. 4 and 4.1).

For a direction d the *front* faces are those with ``d . n >= 0``. Each
connected component (over shared edges) of front faces is a face set L_j.
Relaxation (Sec. 4.1): every connected component of the complement F \\ L_j
that touches L_j and whose unsigned projected area ``sum(area_f |n_f . d|)``
is below gamma is added to L_j. Then every face of L_j that is flipped or
overlapped in projection by another face of L_j is marked (Sec. 5, 7;
see :mod:`segment.occlusion`).

Complement components are found on the small graph of front/back
components (nodes) rather than on faces: removing L_j's node j from that
graph splits j's connected part into the complement components of L_j.
One depth-first search per direction gives them all (Tarjan's articulation
points): a DFS child c of j whose low-link does not reach above j carries
its whole DFS subtree away as one component; what is left (the tree minus
j's subtree, plus the children that do reach above j) is one more. Their
projected areas are subtree sums, so each front component's relaxation
costs only the size of what it absorbs.

Everything per direction (components, relaxation, dominance pruning and
the marks of :func:`segment.occlusion.winding_marks`) runs in one compiled
kernel that releases the GIL; directions run on a thread pool.

The face-by-label incidence is kept sparse (CSR over face sets).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Literal

import numba as nb
import numpy as np
import scipy.sparse as sp

from segment.directions import DirectionOptions, sample_directions
from segment.geometry import (
    TOL,
    FaceGraph,
    FaceNeighbours,
    face_graph,
    face_neighbours,
    face_normals_areas,
    group_by_key,
    projection_frame,
)
from segment.occlusion import subset_marks, winding_marks

Progress = Callable[[str, float, str], None]


def _no_progress(stage: str, fraction: float, message: str) -> None:
    return None


@dataclass(frozen=True)
class FaceSetOptions:
    """Options of face-set construction.

    Attributes
    ----------
    gamma : float
        Relaxation threshold on the unsigned projected area of complement
        components, unit-cube units (area; default 0.05, Sec. 8.1).
    sampling : DirectionOptions
        Direction budget and adaptivity (Sec. 4.3).
    min_set_area : float
        Face sets with less surface area than this (unit-cube units) are
        dropped when every one of their faces lies in another kept set: such
        slivers never pay their label cost and only slow the optimizer.
        Default 1e-3 (about 0.05% of a unit sphere's area); 0 keeps all.
    workers : int
        Threads over directions (the kernels release the GIL); default 2.
    kind : {"height_field", "overhang"}
        height_field (default): front faces d . n >= 0, relaxed by gamma,
        with occlusion marks (Sec. 4, 5). overhang: 3D printing (Sec. 8.5,
        Eq. 17): faces with d . n >= -cos(overhang_angle), no relaxation and
        no marks (printing is layer by layer: no C2/C3).
    overhang_angle : float
        Degrees; the largest overhang printed without support, measured from
        the horizontal (default 45: d . n >= -cos 45 deg).
    max_depth : float
        Deformation budget of relaxation, unit-cube units (default inf: the
        paper's area test alone). A complement component is absorbed only
        when its estimated displacement ``min(H, sqrt(a / pi))`` is at most
        this: H its extent along d, a its projected area. A flat sliver on a
        wall seen edge-on needs little, a limb's underside its thickness.
    """

    gamma: float = 0.05
    min_set_area: float = 1e-3
    sampling: DirectionOptions = field(default_factory=DirectionOptions)
    workers: int = 2
    kind: Literal["height_field", "overhang"] = "height_field"
    overhang_angle: float = 45.0
    max_depth: float = float("inf")


@dataclass(frozen=True)
class FaceSets:
    """All face sets of a mesh.

    Attributes
    ----------
    label_directions : (L, 3) float64
        Unit direction of each face set, i.e. of each label (one row per set).
    direction_index : (L,) int64
        Index into ``sampled`` of each face set's direction.
    sampled : (D, 3) float64
        Every sampled direction, in sampling order.
    members_indptr : (L + 1,) int64
        CSR row pointers; the faces of set j are
        ``members[members_indptr[j]:members_indptr[j + 1]]``.
    members : (nnz,) int32
        Face indices, increasing within each set (int32 halves the largest
        array of the pipeline: 600 directions hold about 0.53 m D of them).
    marked : (nnz,) bool
        Aligned with ``members``: flipped or occluded in that set.
    flipped : (nnz,) bool
        Aligned with ``members``: ``d . n < 0`` in that set (subset of marked).
    area : (L,) float64
        Surface area of each face set.
    timings_s : dict
        Seconds per step.
    frames : (L, 3, 3) float64 or None
        Build frames (rows u, v, d) of sets trimmed to a build volume
        (:mod:`segment.buildvolume`); None when no build volume applies.
    """

    label_directions: np.ndarray
    direction_index: np.ndarray
    sampled: np.ndarray
    members_indptr: np.ndarray
    members: np.ndarray
    marked: np.ndarray
    flipped: np.ndarray
    area: np.ndarray
    timings_s: dict
    frames: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.members.dtype != np.int32:  # one representation, whoever built the sets
            object.__setattr__(self, "members", np.ascontiguousarray(self.members, dtype=np.int32))

    @property
    def n_labels(self) -> int:
        return len(self.label_directions)

    def incidence(self, n_faces: int) -> sp.csr_matrix:
        """(n_faces, L) sparse incidence; value 1 = member, 2 = marked member."""
        rows = self.members
        cols = np.repeat(np.arange(self.n_labels), np.diff(self.members_indptr))
        data = np.where(self.marked, 2, 1).astype(np.int8)
        return sp.csr_matrix((data, (rows, cols)), shape=(n_faces, self.n_labels))

    def faces_of(self, j: int) -> np.ndarray:
        return self.members[self.members_indptr[j] : self.members_indptr[j + 1]]


def drop_memberships(fs: FaceSets, drop: np.ndarray) -> FaceSets:
    """The face sets without the memberships where ``drop`` is True.

    Parameters
    ----------
    fs : FaceSets
    drop : (nnz,) bool
        Aligned with ``fs.members``.
    """
    keep = ~drop
    indptr = row_counts(fs.members_indptr, keep.view(np.uint8))
    return FaceSets(
        label_directions=fs.label_directions,
        direction_index=fs.direction_index,
        sampled=fs.sampled,
        members_indptr=indptr,
        members=fs.members[keep],
        marked=fs.marked[keep],
        flipped=fs.flipped[keep],
        area=fs.area,
        timings_s=fs.timings_s,
        frames=fs.frames,
    )


@nb.njit(cache=True)
def row_counts(indptr, flags):
    """(L + 1,) int64 CSR row pointers of the set entries of ``flags`` ((nnz,) uint8)
    in the rows of ``indptr``: no (nnz,) temporary."""
    L = indptr.shape[0] - 1
    out = np.zeros(L + 1, dtype=np.int64)
    for lb in range(L):
        c = 0
        for p in range(indptr[lb], indptr[lb + 1]):
            c += flags[p]
        out[lb + 1] = out[lb] + c
    return out


@dataclass(frozen=True)
class DirectionSets:
    """The kept face sets of one direction, largest area first.

    Attributes
    ----------
    indptr : (k + 1,) int64
        CSR row pointers into ``members``.
    members : (nnz,) int32
        Faces of each set, increasing within a set (int32: 600 directions
        of a 400k-face mesh hold over 10^8 of them).
    marked, flipped : (nnz,) bool
        Aligned with ``members`` (see :class:`FaceSets`).
    area : (k,) float64
        Surface area of each set.
    has_marks : (k,) bool
        False for slivers (area < ``min_area``) whose marks were not computed
        (``marked`` holds zeros there; :func:`segment.occlusion.subset_marks` computes them).
    """

    indptr: np.ndarray
    members: np.ndarray
    marked: np.ndarray
    flipped: np.ndarray
    area: np.ndarray
    has_marks: np.ndarray

    @property
    def n_sets(self) -> int:
        return len(self.area)


@nb.njit(cache=True)
def _front_components(adj, front):
    """Components over shared edges of faces with equal ``front`` (BFS).

    Returns ``(ncomp, comp, cross)``: components numbered by their first
    face, and the face pairs (f < g) across which ``front`` changes, (k, 2).
    """
    m = adj.shape[0]
    comp = np.full(m, -1, dtype=np.int32)
    stack = np.empty(m, dtype=np.int32)
    cross = np.empty((max(16, m // 8), 2), dtype=np.int32)
    nc = 0
    n = 0
    for f in range(m):
        if comp[f] >= 0:
            continue
        fr = front[f]
        comp[f] = n
        stack[0] = f
        top = 0
        while top >= 0:
            x = stack[top]
            top -= 1
            for c in range(3):
                y = adj[x, c]
                if y < 0:
                    continue
                if front[y] != fr:
                    if x < y:
                        if nc == cross.shape[0]:
                            grown = np.empty((2 * nc, 2), dtype=np.int32)
                            grown[:nc] = cross
                            cross = grown
                        cross[nc, 0] = x
                        cross[nc, 1] = y
                        nc += 1
                elif comp[y] < 0:
                    comp[y] = n
                    top += 1
                    stack[top] = y
        n += 1
    return n, comp, cross[:nc]


@nb.njit(cache=True)
def _component_graph(ncomp, comp, cross):
    """Adjacency (CSR, no duplicates) of front and back components, from the
    face pairs across which ``front`` changes."""
    key = np.empty(cross.shape[0], dtype=np.int64)
    for t in range(cross.shape[0]):
        a, b = np.int64(comp[cross[t, 0]]), np.int64(comp[cross[t, 1]])
        if a > b:
            a, b = b, a
        key[t] = a * ncomp + b
    key = np.unique(key)
    src = np.empty(2 * key.shape[0], dtype=np.int64)
    dst = np.empty(2 * key.shape[0], dtype=np.int64)
    for t in range(key.shape[0]):
        a, b = key[t] // ncomp, key[t] % ncomp
        src[2 * t], dst[2 * t] = a, b
        src[2 * t + 1], dst[2 * t + 1] = b, a
    return group_by_key(ncomp, src, dst)


@nb.njit(cache=True)
def _dfs_forest(n, indptr, adj, weight):
    """Iterative DFS over every component: preorder, low-link, subtree sizes
    and weights, parents, and the root of each node's tree.

    Returns ``pre, low, size, subw, parent, by_pre, root``; the nodes of a
    DFS subtree of c are ``by_pre[pre[c]:pre[c] + size[c]]``.
    """
    pre = np.full(n, -1, dtype=np.int64)
    low = np.zeros(n, dtype=np.int64)
    size = np.ones(n, dtype=np.int64)
    subw = weight.copy()
    parent = np.full(n, -1, dtype=np.int64)
    by_pre = np.empty(n, dtype=np.int64)
    root = np.empty(n, dtype=np.int64)
    ptr = np.empty(n, dtype=np.int64)
    stack = np.empty(n, dtype=np.int64)
    counter = 0
    for s in range(n):
        if pre[s] >= 0:
            continue
        top = 0
        stack[0] = s
        pre[s] = low[s] = counter
        by_pre[counter] = s
        counter += 1
        root[s] = s
        ptr[s] = indptr[s]
        while top >= 0:
            v = stack[top]
            if ptr[v] < indptr[v + 1]:
                w = adj[ptr[v]]
                ptr[v] += 1
                if pre[w] < 0:
                    parent[w] = v
                    pre[w] = low[w] = counter
                    by_pre[counter] = w
                    counter += 1
                    root[w] = s
                    ptr[w] = indptr[w]
                    top += 1
                    stack[top] = w
                elif w != parent[v]:
                    low[v] = min(low[v], pre[w])
            else:
                top -= 1
                p = parent[v]
                if p >= 0:
                    low[p] = min(low[p], low[v])
                    size[p] += size[v]
                    subw[p] += subw[v]
    return pre, low, size, subw, parent, by_pre, root


@nb.njit(cache=True)
def _shallow(extent, area, max_depth):
    """A complement component's estimated displacement is within ``max_depth``."""
    return min(extent, np.sqrt(area / np.pi)) <= max_depth


@nb.njit(cache=True)
def _rest_shallow(j, rest, pre, size, root, parent, low, g_ptr, g_adj, ranges, max_depth):
    """:func:`_shallow` for the part of j's tree that stays with j's parent: the
    tree before and after j's subtree in preorder, plus j's children that reach
    above j (``ranges`` from :func:`_subtree_ranges`)."""
    if np.sqrt(rest / np.pi) <= max_depth:
        return True
    sub_lo, sub_hi, pre_lo, pre_hi, suf_lo, suf_hi = ranges
    r = root[j]
    lo, hi = np.inf, -np.inf
    if pre[j] > pre[r]:
        lo, hi = pre_lo[pre[j] - 1], pre_hi[pre[j] - 1]
    after = pre[j] + size[j]
    if after < pre[r] + size[r]:
        lo, hi = min(lo, suf_lo[after]), max(hi, suf_hi[after])
    for q in range(g_ptr[j], g_ptr[j + 1]):
        c = g_adj[q]
        if parent[c] == j and low[c] < pre[j]:
            lo, hi = min(lo, sub_lo[c]), max(hi, sub_hi[c])
    return hi - lo <= max_depth


@nb.njit(cache=True)
def _subtree_ranges(ncomp, by_pre, parent, root, pre, size, c_lo, c_hi):
    """Height ranges along d: of every DFS subtree, and of every preorder prefix
    and suffix within its tree (children come after parents in preorder)."""
    lo, hi = c_lo.copy(), c_hi.copy()
    for p in range(ncomp - 1, -1, -1):
        v = by_pre[p]
        u = parent[v]
        if u >= 0:
            lo[u], hi[u] = min(lo[u], lo[v]), max(hi[u], hi[v])
    pre_lo, pre_hi = np.empty(ncomp), np.empty(ncomp)
    suf_lo, suf_hi = np.empty(ncomp), np.empty(ncomp)
    for p in range(ncomp):
        v = by_pre[p]
        first = pre[root[v]] == p
        pre_lo[p] = c_lo[v] if first else min(pre_lo[p - 1], c_lo[v])
        pre_hi[p] = c_hi[v] if first else max(pre_hi[p - 1], c_hi[v])
    for p in range(ncomp - 1, -1, -1):
        v = by_pre[p]
        r = root[v]
        last = pre[r] + size[r] - 1 == p
        suf_lo[p] = c_lo[v] if last else min(suf_lo[p + 1], c_lo[v])
        suf_hi[p] = c_hi[v] if last else max(suf_hi[p + 1], c_hi[v])
    return lo, hi, pre_lo, pre_hi, suf_lo, suf_hi


@nb.njit(cache=True)
def _side_sets(F, A, nbr, uv, area2, flip, ncomp, c_ptr, c_faces, g_ptr, g_adj, pa, pre, low, size, subw,
               parent, by_pre, root, is_front, gamma, eps, marks, min_area, ranges, max_depth):
    """The sets of one side (see :func:`_direction_sets`) from the shared
    component structure; ``is_front`` (ncomp,) says which components are
    front for this side, ``flip`` (m,) which faces are flipped; ``ranges``
    the height ranges along d of :func:`_subtree_ranges`."""
    sub_lo, sub_hi = ranges[0], ranges[1]
    m = F.shape[0]
    # nodes absorbed by each front component (Sec. 4.1): the components of
    # the component graph minus j, in j's tree, with projected area < gamma
    fronts = np.flatnonzero(is_front)
    nsets = fronts.shape[0]
    n_ptr = np.zeros(nsets + 1, dtype=np.int64)
    nodes = np.empty(max(16, ncomp), dtype=np.int64)
    nn = 0
    for t in range(nsets):
        j = fronts[t]
        if nn + ncomp > nodes.shape[0]:
            grown = np.empty(max(2 * nodes.shape[0], nn + ncomp), dtype=np.int64)
            grown[:nn] = nodes[:nn]
            nodes = grown
        nodes[nn] = j
        nn += 1
        rest = subw[root[j]] - pa[j]
        for q in range(g_ptr[j], g_ptr[j + 1]):
            c = g_adj[q]
            if parent[c] == j and (parent[j] < 0 or low[c] >= pre[j]):  # c's subtree splits off
                rest -= subw[c]
                if subw[c] < gamma and _shallow(sub_hi[c] - sub_lo[c], subw[c], max_depth):
                    for p in range(pre[c], pre[c] + size[c]):
                        nodes[nn] = by_pre[p]
                        nn += 1
        if parent[j] >= 0 and rest < gamma and _rest_shallow(j, rest, pre, size, root, parent, low, g_ptr, g_adj,
                                                             ranges, max_depth):
            # what stays connected to j's parent: the tree minus j's subtree,
            # plus j's children that do not split off
            r = root[j]
            for p in range(pre[r], pre[j]):
                nodes[nn] = by_pre[p]
                nn += 1
            for p in range(pre[j] + size[j], pre[r] + size[r]):
                nodes[nn] = by_pre[p]
                nn += 1
            for q in range(g_ptr[j], g_ptr[j + 1]):
                c = g_adj[q]
                if parent[c] == j and low[c] < pre[j]:
                    for p in range(pre[c], pre[c] + size[c]):
                        nodes[nn] = by_pre[p]
                        nn += 1
        n_ptr[t + 1] = nn

    # faces and areas of the sets
    nf = np.zeros(nsets, dtype=np.int64)
    area = np.zeros(nsets)
    for t in range(nsets):
        for q in range(n_ptr[t], n_ptr[t + 1]):
            c = nodes[q]
            nf[t] += c_ptr[c + 1] - c_ptr[c]
            for p in range(c_ptr[c], c_ptr[c + 1]):
                area[t] += A[c_faces[p]]
    order = np.argsort(-area, kind="mergesort")

    # dominance pruning, largest first: a set whose faces all lie in one
    # larger kept set that marks none of them adds no labeling option
    owner = np.full(m, -1, dtype=np.int64)
    owner_mark = np.zeros(m, dtype=np.bool_)
    inset = np.zeros(m, dtype=np.bool_)
    slot = np.full(m, -1, dtype=np.int32)
    total = 0
    for t in range(nsets):
        total += nf[t]
    out_members = np.empty(total, dtype=np.int32)
    out_marked = np.zeros(total, dtype=np.bool_)
    out_ptr = np.zeros(nsets + 1, dtype=np.int64)
    out_area = np.empty(nsets)
    out_done = np.zeros(nsets, dtype=np.bool_)
    kept = 0
    pos = 0
    for t in order:
        k = nf[t]
        fs = out_members[pos : pos + k]
        w = 0
        if k * 20 > m:  # large set: sorted by a scan over all faces
            for q in range(n_ptr[t], n_ptr[t + 1]):
                c = nodes[q]
                for p in range(c_ptr[c], c_ptr[c + 1]):
                    inset[c_faces[p]] = True
            for f in range(m):
                if inset[f]:
                    fs[w] = f
                    w += 1
                    inset[f] = False
        else:
            for q in range(n_ptr[t], n_ptr[t + 1]):
                c = nodes[q]
                for p in range(c_ptr[c], c_ptr[c + 1]):
                    fs[w] = c_faces[p]
                    w += 1
            fs.sort()
        o = owner[fs[0]]
        dominated = o >= 0
        if dominated:
            for f in fs:
                if owner[f] != o or owner_mark[f]:
                    dominated = False
                    break
        if dominated:
            continue
        mk = out_marked[pos : pos + k]
        done = True
        if marks and area[t] >= min_area:
            winding_marks(uv, F, nbr, area2, flip, fs, eps, slot, mk)
        elif marks:  # a sliver: marked later only if kept for coverage
            done = False
        for q in range(k):
            f = fs[q]
            if owner[f] < 0:
                owner[f] = kept
                owner_mark[f] = mk[q] or not done  # unknown marks: dominate nothing
        out_done[kept] = done
        out_area[kept] = area[t]
        kept += 1
        pos += k
        out_ptr[kept] = pos
    flipped = np.empty(pos, dtype=np.bool_)
    for q in range(pos):
        flipped[q] = flip[out_members[q]]
    return (
        out_ptr[: kept + 1].copy(),
        out_members[:pos].copy(),
        out_marked[:pos].copy(),
        flipped,
        out_area[:kept].copy(),
        out_done[:kept].copy(),
    )


@nb.njit(cache=True, nogil=True)
def _direction_sets(V, F, N, A, adj, nbr, frame, d, gamma, front_tol, eps, marks, min_area, pair, max_depth):
    """Relaxed face sets of direction d (and of -d when ``pair``), dominance-
    pruned, with marks.

    d and -d share everything but the side: when no face has |d . n| within
    the tolerance, the front faces of -d are the back faces of d, so both
    have the same components, component graph and DFS forest, and -d's
    projection is d's mirrored, (u, -v), with exactly negated signed areas.

    Returns ``(shared, out_d, out_minus_d)``; each ``out`` is ``indptr,
    members, marked, flipped, area, has_marks`` of the kept sets, largest
    area first (see :func:`direction_face_sets`); ``shared`` is False when -d
    was asked for but could not share (``out_minus_d`` is then empty).
    """
    m = F.shape[0]
    s = np.empty(m)
    area2 = np.zeros(m)
    uv = np.empty((V.shape[0] if marks else 0, 2))
    if marks:
        for v in range(V.shape[0]):  # the same products for every face: shared corners stay bit-identical
            uv[v, 0] = V[v, 0] * frame[0, 0] + V[v, 1] * frame[0, 1] + V[v, 2] * frame[0, 2]
            uv[v, 1] = V[v, 0] * frame[1, 0] + V[v, 1] * frame[1, 1] + V[v, 2] * frame[1, 2]
        for f in range(m):
            a, b, c = F[f, 0], F[f, 1], F[f, 2]
            area2[f] = (uv[b, 0] - uv[a, 0]) * (uv[c, 1] - uv[a, 1]) - (uv[b, 1] - uv[a, 1]) * (uv[c, 0] - uv[a, 0])
    front = np.empty(m, dtype=np.bool_)
    flip = np.empty(m, dtype=np.bool_)
    for f in range(m):
        s[f] = N[f, 0] * d[0] + N[f, 1] * d[1] + N[f, 2] * d[2]
        front[f] = s[f] >= -front_tol
        flip[f] = not front[f]
    ncomp, comp, cross = _front_components(adj, front)
    pa = np.zeros(ncomp)
    is_front = np.zeros(ncomp, dtype=np.bool_)
    for f in range(m):
        pa[comp[f]] += A[f] * abs(s[f])
        is_front[comp[f]] = front[f]
    c_ptr, c_faces = group_by_key(ncomp, comp, np.arange(m))
    g_ptr, g_adj = _component_graph(ncomp, comp, cross)
    pre, low, size, subw, parent, by_pre, root = _dfs_forest(ncomp, g_ptr, g_adj, pa)
    c_lo = np.full(ncomp, np.inf)
    c_hi = np.full(ncomp, -np.inf)
    for f in range(m):
        for k in range(3):
            v = F[f, k]
            h = V[v, 0] * d[0] + V[v, 1] * d[1] + V[v, 2] * d[2]
            c_lo[comp[f]], c_hi[comp[f]] = min(c_lo[comp[f]], h), max(c_hi[comp[f]], h)
    rng = (_subtree_ranges(ncomp, by_pre, parent, root, pre, size, c_lo, c_hi), max_depth)

    out_d = _side_sets(F, A, nbr, uv, area2, flip, ncomp, c_ptr, c_faces, g_ptr, g_adj, pa, pre, low, size, subw,
                       parent, by_pre, root, is_front, gamma, eps, marks, min_area, *rng)
    shared = pair
    if pair:
        for f in range(m):
            if abs(s[f]) <= front_tol:  # front for both sides: the partitions differ
                shared = False
                break
    if not shared:
        return shared, out_d, _side_sets(F, A, nbr, uv, area2, flip, 0, c_ptr, c_faces, g_ptr, g_adj, pa, pre, low,
                                         size, subw, parent, by_pre, root, is_front[:0], gamma, eps, False, min_area,
                                         *rng)
    uv2 = uv.copy()
    for v in range(uv2.shape[0]):
        uv2[v, 1] = -uv2[v, 1]
    out_m = _side_sets(F, A, nbr, uv2, -area2, front, ncomp, c_ptr, c_faces, g_ptr, g_adj, pa, pre, low, size, subw,
                       parent, by_pre, root, ~is_front, gamma, eps, marks, min_area, *rng)
    return shared, out_d, out_m


def direction_face_sets(
    V: np.ndarray,
    F: np.ndarray,
    N: np.ndarray,
    A: np.ndarray,
    g: FaceGraph,
    d: np.ndarray,
    gamma: float,
    marks: bool = True,
    front_dot: float | None = None,
    nbr: FaceNeighbours | None = None,
    min_area: float = 0.0,
    max_depth: float = np.inf,
) -> DirectionSets:
    """Relaxed face sets and their marks for one direction.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    N : (m, 3) float64
        Unit face normals.
    A : (m,) float64
        Face areas.
    g : FaceGraph
    d : (3,) float64
        Unit direction.
    gamma : float
        Relaxation threshold (projected area).
    marks : bool
        Compute occlusion marks (False: all marks false, as for printing).
    min_area : float
        Sets with less area get no marks yet (``has_marks`` false).
    front_dot : float, optional
        Faces with d . n >= -front_dot are "front" (default ``TOL.front_dot``).
    nbr : FaceNeighbours, optional
        ``face_neighbours(F, g)``, when the caller has it.
    max_depth : float
        Deformation budget of relaxation (see :class:`FaceSetOptions`).

    Returns
    -------
    DirectionSets
    """
    _, out, _ = _kernel(V, F, N, A, g, d, gamma, marks, front_dot, nbr, min_area, max_depth, pair=False)
    return DirectionSets(*out)


def _kernel(V, F, N, A, g, d, gamma, marks, front_dot, nbr, min_area, max_depth, pair):
    """Call :func:`_direction_sets` with the arguments of :func:`direction_face_sets`."""
    nbr = face_neighbours(F, g) if nbr is None else nbr
    d = np.asarray(d, dtype=np.float64)
    # projected in the kernel: a BLAS product here would wake BLAS threads
    # that spin on the core the other direction's thread is using
    return _direction_sets(
        V, F, N, A, nbr.across, nbr.consistent, projection_frame(d), d, float(gamma),
        float(TOL.front_dot if front_dot is None else front_dot), float(TOL.overlap_area), bool(marks),
        float(min_area), bool(pair), float(max_depth),
    )


def antipodal_face_sets(
    V: np.ndarray,
    F: np.ndarray,
    N: np.ndarray,
    A: np.ndarray,
    g: FaceGraph,
    d: np.ndarray,
    gamma: float,
    marks: bool = True,
    front_dot: float | None = None,
    nbr: FaceNeighbours | None = None,
    min_area: float = 0.0,
    max_depth: float = np.inf,
) -> tuple[DirectionSets, DirectionSets]:
    """:func:`direction_face_sets` of d and of -d, sharing their components.

    Same parameters; returns the sets of d and those of -d. Where a face is
    edge-on (|d . n| within the tolerance, front for both), -d is computed
    on its own.
    """
    nbr = face_neighbours(F, g) if nbr is None else nbr
    shared, out, out_m = _kernel(V, F, N, A, g, d, gamma, marks, front_dot, nbr, min_area, max_depth, pair=True)
    if not shared:
        _, out_m, _ = _kernel(V, F, N, A, g, -np.asarray(d, dtype=np.float64), gamma, marks, front_dot, nbr,
                              min_area, max_depth, pair=False)
    return DirectionSets(*out), DirectionSets(*out_m)


def _antipodal_pairs(D: np.ndarray) -> list[tuple[int, int | None]]:
    """Index pairs (i, j) with D[j] == -D[i] exactly (the samplers emit every
    direction with its antipode), and (i, None) for the rest."""
    where = {(-D[i]).tobytes(): i for i in range(len(D))}
    used = np.zeros(len(D), dtype=bool)
    out: list[tuple[int, int | None]] = []
    for i in range(len(D)):
        if used[i]:
            continue
        used[i] = True
        j = where.get(D[i].tobytes())  # D[i] == -D[j]
        if j is not None and not used[j]:
            used[j] = True
            out.append((i, j))
        else:
            out.append((i, None))
    return out


@nb.njit(cache=True)
def _add_cover(cover, indptr, members, keep):
    """Add one to ``cover`` at every face of each set j with ``keep[j]``."""
    for j in range(len(indptr) - 1):
        if keep[j]:
            for p in range(indptr[j], indptr[j + 1]):
                cover[members[p]] += 1


@nb.njit(cache=True)
def _bare_sets(cover, indptr, members):
    """(k,) bool: the sets holding a face with ``cover`` 0."""
    k = len(indptr) - 1
    out = np.zeros(k, dtype=np.bool_)
    for j in range(k):
        for p in range(indptr[j], indptr[j + 1]):
            if cover[members[p]] == 0:
                out[j] = True
                break
    return out


@nb.njit(cache=True, nogil=True)
def _copy_kept(indptr, members, marked, flipped, keep, out_members, out_marked, out_flipped, pos):
    """Write the sets j with ``keep[j]``, in order, into the ``out_`` arrays from ``pos`` on."""
    for j in range(len(indptr) - 1):
        if keep[j]:
            for p in range(indptr[j], indptr[j + 1]):
                out_members[pos] = members[p]
                out_marked[pos] = marked[p]
                out_flipped[pos] = flipped[p]
                pos += 1


def compute_face_sets(
    V: np.ndarray,
    F: np.ndarray,
    options: FaceSetOptions = FaceSetOptions(),
    rng: np.random.Generator | None = None,
    progress: Progress = _no_progress,
    fixed_directions: np.ndarray | None = None,
) -> FaceSets:
    """Sample directions adaptively and build every relaxed, marked face set.

    Parameters
    ----------
    V : (n, 3) float64
        Vertices, unit-cube scale (gamma is an area in that scale).
    F : (m, 3) int64
    options : FaceSetOptions
    rng : numpy.random.Generator, optional
        Seeded generator (default seed 0).
    progress : callable, optional
        ``progress(stage, fraction, message)``.
    fixed_directions : (D, 3) float64, optional
        Use these directions instead of sampling (no adaptivity).

    Returns
    -------
    FaceSets
    """
    rng = np.random.default_rng(0) if rng is None else rng
    t0 = time.perf_counter()
    N, A = face_normals_areas(V, F)
    g = face_graph(F)
    nbr = face_neighbours(F, g)
    t_graph = time.perf_counter() - t0
    results: list[DirectionSets | None] = []
    dirs: list[np.ndarray] = []
    budget = options.sampling.budget if fixed_directions is None else len(fixed_directions)
    if options.kind == "overhang":
        gamma, marks, front_dot = 0.0, False, float(np.cos(np.radians(options.overhang_angle)))
    else:
        gamma, marks, front_dot = options.gamma, True, None

    def run(D: np.ndarray) -> np.ndarray:
        done0 = len(dirs)
        res: list[DirectionSets | None] = [None] * len(D)
        extra = (gamma, marks, front_dot, nbr, options.min_set_area, options.max_depth)
        with ThreadPoolExecutor(max_workers=max(1, options.workers)) as ex:
            futs: dict = {}
            for i, j in _antipodal_pairs(D):
                if j is None:
                    futs[ex.submit(direction_face_sets, V, F, N, A, g, D[i], *extra)] = (i,)
                else:
                    futs[ex.submit(antipodal_face_sets, V, F, N, A, g, D[i], *extra)] = (i, j)
            done = 0
            for fut in as_completed(futs):
                out = fut.result()
                for i, r in zip(futs[fut], out if isinstance(out, tuple) else (out,), strict=False):
                    res[i] = r
                    done += 1
                progress("facesets", min(1.0, (done0 + done) / budget), f"direction {done0 + done}/{budget}")
        results.extend(res)
        dirs.extend(list(D))
        return np.array([r.area.max() if r.n_sets else 0.0 for r in res])

    t1 = time.perf_counter()
    if fixed_directions is None:
        sample_directions(run, options.sampling, rng)
    else:
        run(np.asarray(fixed_directions, dtype=np.float64))
    # coverage: a face in no set gets a direction along its own normal
    covered = np.zeros(len(F), dtype=bool)
    for r in results:
        covered[r.members] = True
    while not covered.all():
        f = int(np.flatnonzero(~covered)[0])
        degenerate = not np.linalg.norm(N[f]) > 0
        run(np.array([[0.0, 0.0, 1.0]]) if degenerate else N[f][None])
        covered[results[-1].members] = True
        covered[f] |= degenerate  # degenerate face: no direction sees it; keep going
    t_sets = time.perf_counter() - t1

    # drop slivers whose faces are covered elsewhere; keep those needed for
    # coverage. Per direction, so that nothing of the size of all
    # directions' members exists twice.
    t2 = time.perf_counter()
    area = np.concatenate([r.area for r in results])
    sizes = np.concatenate([np.diff(r.indptr) for r in results])
    didx = np.repeat(np.arange(len(results)), [r.n_sets for r in results])
    first = np.concatenate([[0], np.cumsum([r.n_sets for r in results])])
    big = area >= options.min_set_area
    keep = big.copy()
    cover = np.zeros(len(F), dtype=np.int64)
    for i, r in enumerate(results):
        _add_cover(cover, r.indptr, r.members, big[first[i] : first[i + 1]])
    orphans = []  # small sets holding a face no big set covers
    for i, r in enumerate(results):
        if r.n_sets == 0:
            continue
        bare = _bare_sets(cover, r.indptr, r.members)
        orphans += [(i, int(j)) for j in np.flatnonzero(bare & ~big[first[i] : first[i + 1]])]
    for i, j in sorted(orphans, key=lambda ij: -area[first[ij[0]] + ij[1]]):
        fs = results[i].members[results[i].indptr[j] : results[i].indptr[j + 1]]
        if (cover[fs] == 0).any():
            keep[first[i] + j] = True
            cover[fs] += 1
            if not results[i].has_marks[j]:
                r = results[i]
                r.marked[r.indptr[j] : r.indptr[j + 1]] = subset_marks(V, F, N, nbr.consistent, dirs[i], fs)
    # each direction's kept sets go to their place in the joined arrays, on two
    # threads (the copy is bound by memory and first-touch page faults)
    kept_nnz = np.bincount(didx, weights=sizes * keep, minlength=len(results)).astype(np.int64)
    at = np.concatenate([[0], np.cumsum(kept_nnz)])
    total = int(at[-1])
    members = np.empty(total, dtype=np.int32)
    marked = np.empty(total, dtype=bool)
    flipped = np.empty(total, dtype=bool)

    def copy(span: tuple[int, int]) -> None:
        for i in range(*span):
            r = results[i]
            _copy_kept(r.indptr, r.members, r.marked, r.flipped, keep[first[i] : first[i + 1]], members, marked,
                       flipped, at[i])
            results[i] = None  # free as we go

    half = int(np.searchsorted(at, total / 2))
    spans = [(0, half), (half, len(results))] if options.workers > 1 else [(0, len(results))]
    with ThreadPoolExecutor(len(spans)) as ex:
        list(ex.map(copy, spans))
    indptr = np.zeros(int(keep.sum()) + 1, dtype=np.int64)
    np.cumsum(sizes[keep], out=indptr[1:])
    sampled = np.array(dirs)
    didx_a = didx[keep].astype(np.int64)
    return FaceSets(
        label_directions=sampled[didx_a],
        direction_index=didx_a,
        sampled=sampled,
        members_indptr=indptr,
        members=members,
        marked=marked,
        flipped=flipped,
        area=area[keep],
        timings_s={"graph": t_graph, "facesets_and_marks": t_sets, "assemble": time.perf_counter() - t2},
    )
