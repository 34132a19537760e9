"""Face sets per fabrication direction (Herholz et al. 2015, Sec. 4 and 4.1).

For a direction d the *front* faces are those with ``d . n >= 0``. Each
connected component (over shared edges) of front faces is a face set L_j.
Relaxation (Sec. 4.1): every connected component of the complement F \\ L_j
that touches L_j and whose unsigned projected area ``sum(area_f |n_f . d|)``
is below gamma is added to L_j. Then every face of L_j that is flipped or
overlapped in projection by another face of L_j is marked (Sec. 5, 7;
see :mod:`segment.occlusion`).

Complement components are found on the small graph of front/back
components (nodes) rather than on faces: removing L_j's node from that graph
and taking connected components gives the complement components of L_j. A
leaf node (one neighbour) cannot disconnect the graph, which settles most
tiny components without a graph search.

The face-by-label incidence is kept sparse (CSR over face sets).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components as _cc

from segment.directions import DirectionOptions, sample_directions
from segment.geometry import TOL, FaceGraph, face_graph, face_normals_areas, projection_frame
from segment.occlusion import occlusion_marks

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
    directions : DirectionOptions
        Sampling budget and adaptivity.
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
    """

    gamma: float = 0.05
    min_set_area: float = 1e-3
    directions: DirectionOptions = field(default_factory=DirectionOptions)
    workers: int = 2
    kind: Literal["height_field", "overhang"] = "height_field"
    overhang_angle: float = 45.0


@dataclass(frozen=True)
class FaceSets:
    """All face sets of a mesh.

    Attributes
    ----------
    directions : (L, 3) float64
        Unit direction of each face set (one row per face set).
    direction_index : (L,) int64
        Index into ``sampled`` of each face set's direction.
    sampled : (D, 3) float64
        Every sampled direction, in sampling order.
    members_indptr : (L + 1,) int64
        CSR row pointers; the faces of set j are
        ``members[members_indptr[j]:members_indptr[j + 1]]``.
    members : (nnz,) int64
        Face indices, increasing within each set.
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

    directions: np.ndarray
    direction_index: np.ndarray
    sampled: np.ndarray
    members_indptr: np.ndarray
    members: np.ndarray
    marked: np.ndarray
    flipped: np.ndarray
    area: np.ndarray
    timings_s: dict
    frames: np.ndarray | None = None

    @property
    def n_labels(self) -> int:
        return int(len(self.directions))

    def incidence(self, n_faces: int) -> sp.csr_matrix:
        """(n_faces, L) sparse incidence; value 1 = member, 2 = marked member."""
        rows = self.members
        cols = np.repeat(np.arange(self.n_labels), np.diff(self.members_indptr))
        data = np.where(self.marked, 2, 1).astype(np.int8)
        return sp.csr_matrix((data, (rows, cols)), shape=(n_faces, self.n_labels))

    def faces_of(self, j: int) -> np.ndarray:
        return self.members[self.members_indptr[j] : self.members_indptr[j + 1]]


@dataclass(frozen=True)
class _DirResult:
    members: list[np.ndarray]
    marked: list[np.ndarray]
    flipped: list[np.ndarray]
    area: list[float]


def direction_face_sets(
    V: np.ndarray,
    F: np.ndarray,
    N: np.ndarray,
    A: np.ndarray,
    g: FaceGraph,
    d: np.ndarray,
    gamma: float,
    marks: bool = True,
    min_area: float = 0.0,
    front_dot: float | None = None,
) -> _DirResult:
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
        Compute occlusion marks (False when only areas are needed).
    min_area : float
        Sets smaller than this get ``marked = None`` (computed later only if
        the set is kept for coverage).
    front_dot : float, optional
        Faces with d . n >= -front_dot are "front" (default ``TOL.front_dot``;
        ``cos(overhang)`` for printing).
    """
    m = len(F)
    s = N @ d
    front = s >= -(TOL.front_dot if front_dot is None else front_dot)
    uv = V @ projection_frame(d).T if marks else None  # once per direction, shared by its sets
    same = front[g.dual_i] == front[g.dual_j]
    mm = sp.csr_matrix(
        (np.ones(int(same.sum()), dtype=np.int8), (g.dual_i[same], g.dual_j[same])), shape=(m, m)
    )
    ncomp, comp = _cc(mm, directed=False)
    comp_front = np.zeros(ncomp, dtype=bool)
    comp_front[comp] = front
    pa = np.bincount(comp, weights=A * np.abs(s), minlength=ncomp)
    ci, cj = comp[g.dual_i[~same]], comp[g.dual_j[~same]]
    pairs = np.unique(np.sort(np.stack([ci, cj], 1), axis=1), axis=0) if len(ci) else np.zeros((0, 2), np.int64)
    cg = sp.csr_matrix(
        (np.ones(2 * len(pairs), dtype=np.int8), (np.r_[pairs[:, 0], pairs[:, 1]], np.r_[pairs[:, 1], pairs[:, 0]])),
        shape=(ncomp, ncomp),
    )
    deg = np.diff(cg.indptr)
    _, body = _cc(cg, directed=False)
    body_pa = np.bincount(body, weights=pa)
    order = np.argsort(comp, kind="stable")
    starts = np.searchsorted(comp[order], np.arange(ncomp + 1))
    faces_of = lambda c: order[starts[c] : starts[c + 1]]  # noqa: E731

    sets: list[np.ndarray] = []
    for j in np.flatnonzero(comp_front):
        added: list[int] = []
        if deg[j] == 1:
            rest = body_pa[body[j]] - pa[j]
            if rest < gamma:
                added = [c for c in np.flatnonzero(body == body[j]) if c != j]
        elif deg[j] > 1:
            keep = np.ones(ncomp, dtype=bool)
            keep[j] = False
            sub = cg[keep][:, keep]
            nsub, sublab = _cc(sub, directed=False)
            idx = np.flatnonzero(keep)
            sub_pa = np.bincount(sublab, weights=pa[idx], minlength=nsub)
            nbrs = cg.indices[cg.indptr[j] : cg.indptr[j + 1]]
            touch = np.unique(sublab[np.searchsorted(idx, nbrs)])
            small = touch[sub_pa[touch] < gamma]
            if len(small):
                added = idx[np.isin(sublab, small)].tolist()
        sets.append(np.sort(np.concatenate([faces_of(j)] + [faces_of(c) for c in added])))

    # Dominance pruning: a set whose faces all lie, unflipped, in one larger
    # front-only-absorbing set of the same direction adds no labeling option
    # that the larger set lacks except fewer occlusion marks, which are
    # checked below before dropping.
    areas = np.array([A[fs].sum() for fs in sets])
    order_sets = np.argsort(-areas, kind="stable")
    best = np.full(m, -1, dtype=np.int64)
    out = _DirResult([], [], [], [])
    kept_marks: dict[int, np.ndarray] = {}
    for k in order_sets:
        fs = sets[k]
        owners = best[fs]
        if owners[0] >= 0 and (owners == owners[0]).all():
            o = int(owners[0])
            pos = np.searchsorted(sets[o], fs)
            if kept_marks[o] is not None and not kept_marks[o][pos].any():
                continue  # dominated by set o: same direction, superset, no marks here
        flipped = ~front[fs]
        if front_dot is not None:  # overhang sets: no marks (no C2/C3)
            mk = np.zeros(len(fs), dtype=bool)
        else:
            mk = occlusion_marks(V, F[fs], N[fs], d, uv) if (marks and areas[k] >= min_area) else None
        kept_marks[int(k)] = mk
        free = best[fs] < 0
        best[fs[free]] = k
        out.members.append(fs)
        out.marked.append(mk)
        out.flipped.append(flipped)
        out.area.append(float(areas[k]))
    return out


def compute_face_sets(
    V: np.ndarray,
    F: np.ndarray,
    options: FaceSetOptions = FaceSetOptions(),
    rng: np.random.Generator | None = None,
    progress: Progress = _no_progress,
    directions: np.ndarray | None = None,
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
    directions : (D, 3) float64, optional
        Use these directions instead of sampling (no adaptivity).

    Returns
    -------
    FaceSets
    """
    rng = np.random.default_rng(0) if rng is None else rng
    t0 = time.perf_counter()
    N, A = face_normals_areas(V, F)
    g = face_graph(F)
    t_graph = time.perf_counter() - t0
    results: list[_DirResult] = []
    dirs: list[np.ndarray] = []
    budget = options.directions.budget if directions is None else len(directions)

    def run(D: np.ndarray) -> np.ndarray:
        done0 = len(dirs)
        with ThreadPoolExecutor(max_workers=max(1, options.workers)) as ex:
            if options.kind == "overhang":
                args = (0.0, False, options.min_set_area, float(np.cos(np.radians(options.overhang_angle))))
            else:
                args = (options.gamma, True, options.min_set_area, None)
            futs = [ex.submit(direction_face_sets, V, F, N, A, g, d, *args) for d in D]
            res = []
            for k, f in enumerate(futs):
                res.append(f.result())
                if k % 8 == 0 or k == len(futs) - 1:
                    progress("facesets", min(1.0, (done0 + k + 1) / budget), f"direction {done0 + k + 1}/{budget}")
        results.extend(res)
        dirs.extend(list(D))
        return np.array([max(r.area) if r.area else 0.0 for r in res])

    t1 = time.perf_counter()
    if directions is None:
        sample_directions(run, options.directions, rng)
    else:
        run(np.asarray(directions, dtype=np.float64))
    # coverage: a face in no set gets a direction along its own normal
    covered = np.zeros(len(F), dtype=bool)
    for r in results:
        for fs in r.members:
            covered[fs] = True
    while not covered.all():
        f = int(np.flatnonzero(~covered)[0])
        run(N[f][None] if np.linalg.norm(N[f]) > 0 else np.array([[0.0, 0.0, 1.0]]))
        for fs in results[-1].members:
            covered[fs] = True
        if np.linalg.norm(N[f]) == 0:
            covered[f] = True  # degenerate face: covered by construction below
    t_sets = time.perf_counter() - t1

    members, marked, flipped, area, didx = [], [], [], [], []
    for i, r in enumerate(results):
        members += r.members
        marked += r.marked
        flipped += r.flipped
        area += r.area
        didx += [i] * len(r.members)
    # drop slivers whose faces are covered elsewhere; keep those needed for coverage
    big = np.array([a >= options.min_set_area for a in area], dtype=bool)
    cover = np.zeros(len(F), dtype=np.int64)
    for k in np.flatnonzero(big):
        cover[members[k]] += 1
    keep = big.copy()
    for k in np.argsort(-np.array(area)):
        if not big[k] and (cover[members[k]] == 0).any():
            keep[k] = True
            cover[members[k]] += 1
    sampled = np.array(dirs)
    for k in np.flatnonzero(keep):
        if marked[k] is None:
            fs = members[k]
            marked[k] = occlusion_marks(V, F[fs], N[fs], sampled[didx[k]])
    kidx = np.flatnonzero(keep)
    members = [members[k] for k in kidx]
    marked = [marked[k] for k in kidx]
    flipped = [flipped[k] for k in kidx]
    area = [area[k] for k in kidx]
    didx = [didx[k] for k in kidx]
    sizes = np.array([len(x) for x in members], dtype=np.int64)
    indptr = np.zeros(len(members) + 1, dtype=np.int64)
    np.cumsum(sizes, out=indptr[1:])
    didx_a = np.array(didx, dtype=np.int64)
    return FaceSets(
        directions=sampled[didx_a],
        direction_index=didx_a,
        sampled=sampled,
        members_indptr=indptr,
        members=np.concatenate(members).astype(np.int64),
        marked=np.concatenate(marked).astype(bool),
        flipped=np.concatenate(flipped).astype(bool),
        area=np.array(area),
        timings_s={"graph": t_graph, "facesets_and_marks": t_sets},
    )
