"""Mold pieces and milled parts as watertight solids (Herholz et al. 2015, Sec. 8.1, 8.2).

Mold piece of segment C with direction d: first every seam edge is extruded
into a contact wall along a direction w shared by the pieces on both sides
(Sec. 3.1's shell pieces, Fig. 3), so that neighbouring pieces touch along
whole wall quads and seal the cavity; w is chosen per seam edge so that both
pieces slide off it (Eq. 4: d_a . m <= 0 <= d_b . m for the wall normal m
from a into b) and as square to the surface as that allows, then averaged per
seam vertex; the wall is narrowed where a seam bends so that its rim never
folds. The piece is the region swept by C plus its walls along +d up to a
planar back orthogonal to d, ``wall`` beyond the highest point (Sec. 8.1:
extruded seams, planar back). Because C is a height field for d (C1 + C2
after deformation) and the walls satisfy Eq. 4, the projected back triangles
do not overlap and the solid is watertight by construction. The contact
width starts at a fifth of the wall thickness and is halved (up to three
times) while pieces overlap or lose their removability; the report lists the
widths tried. At a seam vertex whose rim point, swept along the direction
of a piece meeting there, would enter the cast, the wall is only as wide as
clears it (:func:`rim_clearance`).

Validation: overlaps between pieces and with the cast by manifold3d booleans;
the cavity of the assembled mold (the void of the pieces' union) against the
cast volume (:func:`cavity_check`, tolerance :data:`CAVITY_TOLERANCE`).

Milled part (Sec. 8.2): the region swept by C along -d down to a flat base.

Removability (Sec. 3.4, 9.1; not in the paper): piece k is pulled along d_k.
It is blocked by the cast or by piece j when a ray along +d_k from a point
of piece k hits that obstacle, or a ray along -d_k from a point of the
obstacle hits piece k (vertex-face contacts in both directions). A removal
order repeatedly takes a piece whose blockers have all been removed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from segment.geometry import connected_components, face_graph, face_normals_areas

#: Overlap volume, relative to the cast's bbox diagonal cubed, below which two
#: solids count as touching, not overlapping (manifold3d works in float32).
OVERLAP_TOLERANCE = 1e-9

#: Largest relative difference between the assembled mold's cavity and the cast
#: volume counted as a match (manifold3d works in float32).
CAVITY_TOLERANCE = 1e-4


#: Rounds of the contact walls' own removal test (each takes the walls off the
#: seam edges whose built triangles still lead their piece).
MAX_WALL_ROUNDS = 8

#: Where a sweep ends: a plane orthogonal to its direction, or a shell.
SweepBack = Literal["plane", "shell"]
#: How mold pieces are backed: all planar, all shells, or planar with a shell
#: where a planar back reaches into the cast or another piece
#: (:func:`mold.assembly.build_assembly`).
PieceBack = Literal["plane", "shell", "mixed"]


@dataclass(frozen=True)
class Solid:
    """A closed triangle mesh: V (n, 3) float64, F (m, 3) int64, outward."""

    V: np.ndarray
    F: np.ndarray


def body_count(F: np.ndarray) -> int:
    """Connected bodies of a surface (faces joined by shared edges)."""
    g = face_graph(F)
    n, _ = connected_components(len(F), g.dual_i, g.dual_j)
    return n


def signed_volume(V: np.ndarray, F: np.ndarray) -> float:
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def sweep_solid(V: np.ndarray, F: np.ndarray, u: np.ndarray, offset: float,
                back: SweepBack = "plane") -> Solid:
    """Solid swept by the surface patch (V, F) along u to its back.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        A height-field patch for u or -u (no overlaps in projection).
    u : (3,) float64
        Unit sweep direction.
    offset : float
        plane: distance of the back plane beyond the patch's extreme point
        along u; shell: the sweep's length.
    back : {"plane", "shell"}
        plane: up to a plane orthogonal to u (a block); shell: the patch
        translated by ``offset * u`` (a shell of constant thickness along u,
        which stays next to its own patch).

    Returns
    -------
    Solid
        Outward oriented (flipped if the construction came out inside-out).
    """
    mask = np.zeros(len(V), dtype=bool)
    mask[F.ravel()] = True
    used = np.flatnonzero(mask)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    P = V[used]
    Fl = remap[F]
    if back == "plane":
        h = P @ u
        Q = P + (h.max() + offset - h)[:, None] * u  # projection onto the back plane
    else:
        Q = P + offset * u
    n = len(P)
    # boundary half-edges of the patch
    he = np.concatenate([Fl[:, [0, 1]], Fl[:, [1, 2]], Fl[:, [2, 0]]])
    key = he[:, 0] * n + he[:, 1]
    rev = he[:, 1] * n + he[:, 0]
    bnd = he[~_contains(rev, key)]
    a, b = bnd[:, 0], bnd[:, 1]
    walls = np.concatenate([np.stack([a, b, b + n], 1), np.stack([a, b + n, a + n], 1)])
    Fs = np.concatenate([Fl[:, ::-1], Fl + n, walls])
    Vs = np.concatenate([P, Q])
    if signed_volume(Vs, Fs) < 0:
        Fs = Fs[:, ::-1]
    return Solid(Vs, Fs)


@dataclass(frozen=True)
class ContactWalls:
    """Contact walls between neighbouring mold pieces (Sec. 3.1, Fig. 3; Sec. 8.1).

    Every seam vertex v gets one rim point ``v + width * w_v``, w_v the
    area-weighted vertex normal of the cast, shared by every piece meeting at
    v; every seam edge (p, q) gets the quad (p, q, q', p') in both pieces on
    its sides, wound oppositely. The pieces thus touch along whole quads
    (no gap, no overlap between them near the cavity) and meet the cavity
    surface at about a right angle instead of in a knife edge. A piece a
    next to b comes off its quad when ``d_a . m <= 0`` for m the quad's
    normal pointing from a into b (Eq. 4, see ``segment.energy``).

    Attributes
    ----------
    V : (n + r, 3) float64
        The cast's vertices followed by the ``r`` rim points.
    patch_V : list of (n_s, 3) float64
        Per segment: the vertices of its patch (cast vertices, then rim
        points; a vertex where the segment's faces meet in several fans
        appears once per fan, so every piece is a manifold solid).
    patch_faces : list of (k_s, 3) int64
        Per segment: its cast faces followed by its wall quads (two
        triangles each), indexing ``patch_V[s]``; a height field for the
        segment's direction wherever Eq. 4 holds.
    patch_global : list of (n_s,) int64
        Per segment: index into ``V`` of each patch vertex.
    blocking_edges : (S,) int64
        Per segment: seam edges whose wall would keep the piece from
        sliding off its neighbour (``d_a . m > tol``).
    blocking_pairs : (k, 2) int64
        Unique (a, b): a wall between a and b keeps a from sliding off b.
    line_edges : (S,) int64
        Per segment: seam edges without a wall at either end, so the pieces
        meet along the seam line there (expect flash): no wall direction
        lets both pieces slide off, or the cast is in the rim's way
        (:func:`rim_clearance`), or the seam bends too sharply.
    seam_edges : int
        Seam edges of the cast (each gives one wall shared by two pieces).
    widths : (r,) float64
        Wall width at each rim point (input units).
    rim : (n,) int64
        Index into ``V`` of each cast vertex's rim point, -1 off the seams.
    """

    V: np.ndarray
    patch_V: list
    patch_faces: list
    patch_global: list
    blocking_edges: np.ndarray
    blocking_pairs: np.ndarray
    line_edges: np.ndarray
    seam_edges: int
    widths: np.ndarray
    rim: np.ndarray


@dataclass(frozen=True)
class WallPlan:
    """What :func:`contact_walls` computes before it knows the width: the
    seams, the wall directions, the width caps and every piece's fans and wall
    quads, shared by all widths tried on one segmentation.

    Attributes
    ----------
    n : int
        Cast vertices.
    S : int
        Segments.
    sv : (r,) int64
        Seam vertices, increasing; the rim point of ``sv[i]`` is ``n + i``.
    wv : (r, 3) float64
        Unit wall direction at each seam vertex.
    cap : (r,) float64
        Largest width at each seam vertex that keeps every rim edge's
        orientation (inf: no limit); :func:`mold.assembly.build_assembly`
        lowers it to :func:`rim_clearance`.
    p, q : (h,) int64
        Seam half-edges (p -> q), each in its own segment's winding.
    seg_of, nb_of : (h,) int64
        Segment of each half-edge's face and of its twin's.
    rim : (n,) int64
        Index of each cast vertex's rim point, -1 off the seams.
    seam_edges : int
    fan_vertex, faces, rim_fans, quads : list
        Per segment: the cast vertex of each fan (its patch's first
        vertices, ``(f_s,)`` int64), its faces on them (``(k_s, 3)``), the
        fans that get a rim point (``(g_s,)``, increasing; the rim copy of
        ``rim_fans[j]`` is patch vertex ``f_s + j``) and the wall triangles
        on those indices (``(2 e_s, 3)``), before degenerate ones go.
    """

    n: int
    S: int
    sv: np.ndarray
    wv: np.ndarray
    cap: np.ndarray
    p: np.ndarray
    q: np.ndarray
    seg_of: np.ndarray
    nb_of: np.ndarray
    rim: np.ndarray
    seam_edges: int
    fan_vertex: list
    faces: list
    rim_fans: list
    quads: list


def wall_plan(V: np.ndarray, F: np.ndarray, segment_of_face: np.ndarray, directions: np.ndarray) -> WallPlan:
    """The width-independent part of :func:`contact_walls` (same parameters, no width)."""
    n, m = len(V), len(F)
    S = len(directions)
    N, A = face_normals_areas(V, F)
    vn = np.zeros((n, 3))
    for k in range(3):
        np.add.at(vn, F[:, k], N * A[:, None])
    nrm = np.linalg.norm(vn, axis=1)
    vn /= np.where(nrm > 0, nrm, 1.0)[:, None]
    # half-edges (p -> q) of each face, and their twins
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    hf = np.tile(np.arange(m), 3)
    key = he[:, 0] * n + he[:, 1]
    rev = he[:, 1] * n + he[:, 0]
    twin = _find(key, rev)
    # twins within the same segment (an edge may carry more than two faces)
    sg = segment_of_face[hf].astype(np.int64) * (n * n)
    twin_same = _find(sg + key, sg + rev)
    seam = (twin >= 0) & (twin_same < 0) & (segment_of_face[hf] != segment_of_face[hf[np.maximum(twin, 0)]])
    sv = np.unique(he[seam])
    # wall direction per seam vertex: the best for all its seam edges at once,
    # among their own best directions, their mean and the pieces' directions
    one = np.flatnonzero(seam & (he[:, 0] < he[:, 1]))
    fa, fb = hf[one], hf[twin[one]]
    da, db = directions[segment_of_face[fa]], directions[segment_of_face[fb]]
    we = _edge_wall_directions(V, F, N, fa, fb, he[one], da, db)
    acc = np.zeros((n, 3))
    np.add.at(acc, he[one, 0], we)
    np.add.at(acc, he[one, 1], we)
    nrm = np.linalg.norm(acc[sv], axis=1)
    mean = np.where(nrm[:, None] > 1e-9, acc[sv] / np.maximum(nrm, 1e-300)[:, None], vn[sv])
    wv = _vertex_wall_directions(V, F, N, fa, fb, he[one], da, db, we, sv, mean)
    wv_all = vn.copy()
    wv_all[sv] = wv
    # width cap per seam vertex, so that the rim of every wall keeps its edge's
    # orientation (rim points of an edge whose ends have different wall
    # directions approach each other by width * |w_p - w_q|)
    cap = np.full(n, np.inf)
    el = np.linalg.norm(V[he[one, 1]] - V[he[one, 0]], axis=1)
    lim = 0.5 * el / np.maximum(np.linalg.norm(wv_all[he[one, 0]] - wv_all[he[one, 1]], axis=1), 1e-12)
    np.minimum.at(cap, he[one, 0], lim)
    np.minimum.at(cap, he[one, 1], lim)
    rim = np.full(n, -1, dtype=np.int64)
    rim[sv] = n + np.arange(len(sv))
    # Wall quads: two triangles continuing the face's winding across (p, q),
    # split along the diagonal from the smaller vertex id to the other's rim
    # point, so that the pieces on both sides triangulate a (non-planar) quad
    # the same way.
    # Per piece, vertices where the piece's faces meet in several fans (its
    # boundary passes twice) are split into one copy per fan, and so are their
    # rim points: otherwise the walls of both passes would share one side edge
    # and the piece would not be a manifold solid. Fans: face corners linked
    # across the piece's interior edges.
    hk = np.repeat(np.arange(3), m)
    start = 3 * hf + hk
    end = 3 * hf + (hk + 1) % 3
    inner = twin_same >= 0
    tw = twin_same[inner]
    _, fan = connected_components(3 * m, np.r_[start[inner], end[inner]], np.r_[end[tw], start[tw]])
    corner_vertex = F.ravel()
    hs = np.flatnonzero(seam)
    seg_of = segment_of_face[hf[seam]]
    fan_vertices, patch_faces, rim_fan_list, quads = [], [], [], []
    for s_ in range(S):
        faces = np.flatnonzero(segment_of_face == s_)
        corners = (3 * faces[:, None] + np.arange(3)).ravel()
        fans, local = np.unique(fan[corners], return_inverse=True)
        fan_vertex = np.zeros(len(fans), dtype=np.int64)
        fan_vertex[local] = corner_vertex[corners]
        mine = hs[seg_of == s_]
        fp = np.searchsorted(fans, fan[start[mine]])
        fq = np.searchsorted(fans, fan[end[mine]])
        rim_fans = np.unique(np.r_[fp, fq])
        rim_local = np.full(len(fans), -1, dtype=np.int64)
        rim_local[rim_fans] = len(fans) + np.arange(len(rim_fans))
        # same split as _wall_triangles, on this piece's (fan) vertices
        lo_ = he[mine, 0] < he[mine, 1]
        a1 = np.where(lo_[:, None], np.stack([fq, fp, rim_local[fq]], 1), np.stack([fq, fp, rim_local[fp]], 1))
        a2 = np.where(
            lo_[:, None],
            np.stack([rim_local[fq], fp, rim_local[fp]], 1),
            np.stack([fq, rim_local[fp], rim_local[fq]], 1),
        )
        fan_vertices.append(fan_vertex)
        patch_faces.append(local.reshape(-1, 3))
        rim_fan_list.append(rim_fans)
        quads.append(np.concatenate([a1, a2]))
    return WallPlan(n=n, S=S, sv=sv, wv=wv, cap=cap[sv], p=he[seam, 0], q=he[seam, 1], seg_of=seg_of,
                    nb_of=segment_of_face[hf[twin[seam]]], rim=rim, seam_edges=int(seam.sum() // 2),
                    fan_vertex=fan_vertices, faces=patch_faces, rim_fans=rim_fan_list, quads=quads)


def rim_clearance(plan: WallPlan, V: np.ndarray, F: np.ndarray, directions: np.ndarray,
                  widths: list[float]) -> np.ndarray:
    """Per seam vertex, the widest of ``widths`` at which its rim point clears the cast.

    A rim point is shared by every piece meeting at its seam vertex and is
    swept along each of their directions; where the ray from it along one
    of them enters the cast, that piece's wall collides with the cast when
    it is pulled, although its faces all see out (a neighbour's surface
    rising beyond a concave seam). The wall there must be narrower, down to
    none (the pieces then meet along the seam line).

    Parameters
    ----------
    plan : WallPlan
        :func:`wall_plan` of the cast ``V``, ``F`` and ``directions``.
    V : (n, 3) float64
        Cast vertices.
    F : (m, 3) int64
    directions : (S, 3) float64
        Unit direction of each segment.
    widths : list of float
        Wall widths to try, input units.

    Returns
    -------
    (r,) float64
        The largest width w of ``widths`` such that the rim points at w and at
        every smaller width of ``widths`` clear the cast along the directions
        of all pieces at the vertex; 0 where the smallest does not.
    """
    from segment.ambient import RayCaster

    r = len(plan.sv)
    clear = np.zeros(r)
    if r == 0 or not widths:
        return clear
    rows = np.searchsorted(plan.sv, np.r_[plan.p, plan.q])
    pair = np.unique(rows * plan.S + np.r_[plan.seg_of, plan.seg_of])
    row, seg = pair // plan.S, pair % plan.S
    caster = RayCaster(V, F)
    tmin = 1e-9 * float(np.linalg.norm(np.ptp(V, axis=0)))
    ok = np.ones(r, dtype=bool)
    for w in sorted(widths):
        hit = caster.any_hit(V[plan.sv[row]] + w * plan.wv[row], directions[seg], tmin=tmin, enter_only=True)
        ok[row[hit]] = False
        clear[ok] = w
    return clear


def contact_walls(
    V: np.ndarray,
    F: np.ndarray,
    segment_of_face: np.ndarray,
    directions: np.ndarray,
    width: float,
    tol: float = 1e-6,
    where_blocking: Literal["line", "wall"] = "line",
    plan: WallPlan | None = None,
) -> ContactWalls:
    """Build the shared contact walls of a segmented closed (or open) surface.

    Parameters
    ----------
    V : (n, 3) float64
        Cast vertices (the deformed surface), input units.
    F : (m, 3) int64
        Outward-wound faces.
    segment_of_face : (m,) int64
    directions : (S, 3) float64
        Unit direction of each segment (its piece is pulled along +d).
    width : float
        Wall width along the vertex normal, input units.
    tol : float
        Slack of the separation test ``d_a . m <= tol`` (a unit-vector dot).
    where_blocking : {"line", "wall"}
        At seam edges whose wall, as built, would keep a piece from sliding
        off (Eq. 4 fails for every wall direction there, or the wall
        directions of the edge's two ends twist it): "line" (default) builds
        no wall at that edge's ends (width 0), so the pieces meet along the
        seam line only and still come apart (expect flash there); "wall"
        keeps the full wall, sealing the cavity but interlocking the pieces.
    plan : WallPlan, optional
        :func:`wall_plan` of the same surface, segments and directions,
        when several widths are tried (made here when None).

    Returns
    -------
    ContactWalls
    """
    pl = wall_plan(V, F, segment_of_face, directions) if plan is None else plan
    n, S, sv, rim, p, q, seg_of = pl.n, pl.S, pl.sv, pl.rim, pl.p, pl.q, pl.seg_of
    wd0 = np.zeros(n)
    wd0[sv] = np.minimum(float(width), pl.cap)
    # The walls as built (both triangles of every quad, with the widths of both
    # ends) must let each piece slide off: where one leads its piece's motion,
    # that edge's ends get no wall ("line") and the test runs again.
    blocking = np.zeros(len(p), dtype=bool)
    line = np.zeros(len(p), dtype=bool)
    for _ in range(MAX_WALL_ROUNDS):
        wd = wd0.copy()
        wd[np.r_[p[line], q[line]]] = 0.0
        Vall = np.concatenate([V, V[sv] + wd[sv, None] * pl.wv])
        blocking = _wall_leads(Vall, p, q, rim, directions[seg_of], tol)
        if where_blocking == "wall" or not (blocking & ~line).any():
            break
        line |= blocking
    hard_block = blocking & (where_blocking == "wall")
    pairs = np.unique(np.stack([seg_of[hard_block], pl.nb_of[hard_block]], 1), axis=0).reshape(-1, 2)
    patch_V, patch, patch_global = [], [], []
    for s_ in range(S):
        fan_vertex, rim_fans = pl.fan_vertex[s_], pl.rim_fans[s_]
        Vs = np.concatenate([V[fan_vertex], Vall[rim[fan_vertex[rim_fans]]]])
        # no wall (width 0): the rim point is the cast vertex itself, and the
        # wall's triangles, now degenerate, go, so the piece stays watertight
        flat = rim_fans[wd[fan_vertex[rim_fans]] == 0.0]
        rim_self = np.arange(len(Vs))
        rim_self[len(fan_vertex) + np.searchsorted(rim_fans, flat)] = flat
        walls = rim_self[pl.quads[s_]]
        walls = walls[(walls[:, 0] != walls[:, 1]) & (walls[:, 1] != walls[:, 2]) & (walls[:, 0] != walls[:, 2])]
        patch_V.append(Vs)
        patch.append(np.concatenate([pl.faces[s_], walls]))
        patch_global.append(np.r_[fan_vertex, rim[fan_vertex[rim_fans]]])
    return ContactWalls(
        V=Vall,
        patch_V=patch_V,
        patch_faces=patch,
        patch_global=patch_global,
        blocking_edges=np.bincount(seg_of[blocking & ~line], minlength=S).astype(np.int64),
        blocking_pairs=pairs,
        line_edges=np.bincount(seg_of[(wd[p] == 0.0) & (wd[q] == 0.0)], minlength=S).astype(np.int64),
        seam_edges=pl.seam_edges,
        widths=wd[sv],
        rim=rim,
    )


def _wall_triangles(p: np.ndarray, q: np.ndarray, rim: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k, 3) int64 twice: the two triangles of each half-edge's wall quad, in the
    patch's winding, split along the diagonal from the smaller vertex id to the
    other's rim point (both pieces then triangulate the quad the same way)."""
    lo = (p < q)[:, None]
    a1 = np.where(lo, np.stack([q, p, rim[q]], 1), np.stack([q, p, rim[p]], 1))
    a2 = np.where(lo, np.stack([rim[q], p, rim[p]], 1), np.stack([q, rim[p], rim[q]], 1))
    return a1, a2


def _wall_leads(Vall: np.ndarray, p: np.ndarray, q: np.ndarray, rim: np.ndarray, d: np.ndarray,
                tol: float) -> np.ndarray:
    """(k,) bool: a triangle of half-edge (p, q)'s wall leads its piece pulled
    along d (outward normal m of the piece with ``d . m > tol``, counted only
    for triangles of positive area: a wall of no width is the seam line)."""
    out = np.zeros(len(p), dtype=bool)
    for T in _wall_triangles(p, q, rim):
        a, b, c = Vall[T[:, 0]], Vall[T[:, 1]], Vall[T[:, 2]]
        m = -np.cross(b - a, c - a)  # the piece lies on the cast's outer side: its normal is the patch's reversed
        area2 = np.linalg.norm(m, axis=1)
        ref = np.maximum(np.einsum("ij,ij->i", b - a, b - a), np.einsum("ij,ij->i", c - a, c - a))
        real = area2 > 1e-12 * ref
        out |= real & (np.einsum("ij,ij->i", d, m) > tol * np.maximum(area2, 1e-300))
    return out


def _contains(keys: np.ndarray, queries: np.ndarray, sorted_keys: np.ndarray | None = None) -> np.ndarray:
    """(q,) bool: whether each query is among ``keys`` (``np.isin``, by one sort
    and a binary search: several times faster on int64 keys)."""
    sk = np.sort(keys) if sorted_keys is None else sorted_keys
    if len(sk) == 0:
        return np.zeros(len(queries), dtype=bool)
    return sk[np.searchsorted(sk, queries).clip(0, len(sk) - 1)] == queries


def _find(keys: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """(q,) int64: an index i with ``keys[i] == queries[j]`` for each j, or -1."""
    order = np.argsort(keys)
    pos = np.searchsorted(keys[order], queries).clip(0, len(keys) - 1)
    return np.where(keys[order][pos] == queries, order[pos], -1)


def _wall_margin(W, e, ta, da, db, na, nb) -> np.ndarray:
    """(k,) float64: how well the wall along W (k, 3) at edge e (unit) lets both
    pieces slide off (Eq. 4 for the wall's normal m from a into b, -d_a . m
    and d_b . m) and stays outside both faces (W . n); the smallest of the four."""
    M = np.cross(e, W)
    M /= np.maximum(np.linalg.norm(M, axis=1, keepdims=True), 1e-300)
    M *= np.where(np.einsum("ij,ij->i", M, ta) < 0, -1.0, 1.0)[:, None]
    return np.minimum(np.minimum(-np.einsum("ij,ij->i", M, da), np.einsum("ij,ij->i", M, db)),
                      np.minimum(np.einsum("ij,ij->i", W, na), np.einsum("ij,ij->i", W, nb)))


def _vertex_wall_directions(V, F, N, fa, fb, E, da, db, we, sv, mean) -> np.ndarray:
    """(len(sv), 3) float64: one wall direction per seam vertex ``sv``, the
    candidate with the largest smallest :func:`_wall_margin` over the vertex's
    seam edges. Candidates: each incident edge's best direction ``we``, the
    two pieces' directions (unprojected: a wall along a shared direction has
    no twist between its ends) and the per-vertex ``mean`` of ``we``."""
    k = len(E)
    if k == 0:
        return np.asarray(mean, dtype=np.float64).reshape(-1, 3)
    e = V[E[:, 1]] - V[E[:, 0]]
    e /= np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-300)
    ta = V[E[:, 0]] - V[F[fa]].mean(1)
    ta -= np.einsum("ij,ij->i", ta, e)[:, None] * e
    slot = np.searchsorted(sv, E)  # (k, 2): each edge end's row in sv
    inc_v, inc_k = slot.T.ravel(), np.r_[np.arange(k), np.arange(k)]
    cand_v = np.r_[np.arange(len(sv)), np.tile(inc_v, 3)]
    cand_w = np.concatenate([mean, np.tile(we, (2, 1)), np.tile(da, (2, 1)), np.tile(db, (2, 1))])
    # every candidate against every seam edge of its vertex
    order = np.argsort(inc_v, kind="stable")
    start = np.searchsorted(inc_v[order], np.arange(len(sv) + 1))
    deg = np.diff(start)
    ci = np.repeat(np.arange(len(cand_v)), deg[cand_v])
    offs = np.arange(len(ci)) - np.repeat(np.cumsum(deg[cand_v]) - deg[cand_v], deg[cand_v])
    ek = inc_k[order[start[cand_v[ci]] + offs]]
    marg = _wall_margin(cand_w[ci], e[ek], ta[ek], da[ek], db[ek], N[fa[ek]], N[fb[ek]])
    worst = np.full(len(cand_v), np.inf)
    np.minimum.at(worst, ci, marg)
    best = np.full(len(sv), -1, dtype=np.int64)
    key = np.lexsort((-worst, cand_v))  # per vertex, the largest worst margin first
    first = np.r_[True, cand_v[key][1:] != cand_v[key][:-1]]
    best[cand_v[key][first]] = key[first]
    return cand_w[best]


def _edge_wall_directions(V, F, N, fa, fb, E, da, db, samples: int = 61) -> np.ndarray:
    """Best wall direction w per seam edge between faces ``fa`` (piece a) and ``fb`` (piece b).

    In the plane orthogonal to the edge, w sweeps +-80 degrees around the
    mean normal, and is tried along both directions and their mean. The
    wall lets both pieces slide off when its normal m
    (from a into b) has ``d_a . m <= 0 <= d_b . m`` (Eq. 4). The chosen w
    maximises the smaller of two margins: the Eq. 4 margin
    ``min(-d_a . m, d_b . m)`` and the margin off both faces' tangent
    planes ``min(w . n_a, w . n_b)``; so a wall satisfies Eq. 4 with room to
    spare and stays square to the surface where it can, and where Eq. 4
    cannot hold it is the least interfering one.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    N : (m, 3) float64
        Unit face normals.
    fa, fb : (k,) int64
        The two faces of each seam edge.
    E : (k, 2) int64
        Edge vertices.
    da, db : (k, 3) float64
        Directions of the pieces of ``fa`` and ``fb``.

    Returns
    -------
    (k, 3) float64
        Unit wall directions.
    """
    e = V[E[:, 1]] - V[E[:, 0]]
    e /= np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-300)
    ne = N[fa] + N[fb]
    u1 = ne - np.einsum("ij,ij->i", ne, e)[:, None] * e
    u1 /= np.maximum(np.linalg.norm(u1, axis=1, keepdims=True), 1e-300)
    u2 = np.cross(e, u1)
    # outward tangent of a (from a into b): away from a's centroid, orthogonal to e
    ta = V[E[:, 0]] - V[F[fa]].mean(1)
    ta -= np.einsum("ij,ij->i", ta, e)[:, None] * e
    th = np.deg2rad(np.linspace(-80.0, 80.0, samples))
    W = np.cos(th)[None, :, None] * u1[:, None] + np.sin(th)[None, :, None] * u2[:, None]  # (k, s, 3)
    # and the directions themselves across the edge: a wall along d_a (or d_b,
    # or between) is the one that works when the two directions nearly agree
    extra = np.stack([da, db, da + db], 1)
    extra -= np.einsum("ksj,kj->ks", extra, e)[..., None] * e[:, None]
    nrm = np.linalg.norm(extra, axis=2, keepdims=True)
    extra = np.where(nrm > 1e-9, extra / np.maximum(nrm, 1e-300), u1[:, None])
    W = np.concatenate([W, extra], axis=1)
    M = np.cross(e[:, None], W)
    M *= np.where(np.einsum("ksj,kj->ks", M, ta) < 0, -1.0, 1.0)[..., None]
    g = np.minimum(-np.einsum("ksj,kj->ks", M, da), np.einsum("ksj,kj->ks", M, db))
    out = np.minimum(np.einsum("ksj,kj->ks", W, N[fa]), np.einsum("ksj,kj->ks", W, N[fb]))
    score = np.minimum(g, out)
    best = np.argmax(score, axis=1)
    return W[np.arange(len(E)), best]


def seals(check: dict) -> bool:
    """Whether a :func:`cavity_check` (or :func:`mold.molds.cavity_by_mold`)
    result encloses its cast: the cavity within :data:`CAVITY_TOLERANCE` of it."""
    rel = check["relative_difference"]
    return rel is not None and rel <= CAVITY_TOLERANCE


def cavity_check(pieces: list, cast_volume: float, bodies: int = 1) -> dict:
    """Voids the assembled pieces enclose, against the cast's volume.

    The union of the pieces is split into its boundary shells; a shell of
    negative volume bounds a void the pieces enclose. With sealed contact
    walls the largest void is the cavity and equals the cast; a leak between
    pieces leaves no enclosed cavity (``cavity_volume`` 0); other voids are
    gaps trapped between pieces.

    Parameters
    ----------
    pieces : list of manifold3d.Manifold
    cast_volume : float
        Volume of the (deformed) cast, input units cubed.
    bodies : int
        Separate bodies of the cast: each leaves its own cavity, and the
        ``bodies`` largest voids together are the cavity.

    Returns
    -------
    dict
        ``cavity_volume``, ``cast_volume``, ``relative_difference`` (None for
        an empty cast), ``trapped_gaps`` (count) and ``trapped_gap_volume``.
    """
    import manifold3d as m3d

    U = m3d.Manifold.batch_boolean(pieces, m3d.OpType.Add).to_mesh()
    # shells by edge connectivity, not Manifold.decompose (whose split of voids
    # from their outer shells changed in manifold3d 4)
    V = np.asarray(U.vert_properties, dtype=np.float64)[:, :3]
    F = np.asarray(U.tri_verts, dtype=np.int64)
    voids = sorted((-v for v in shell_volumes(V, F) if v < 0), reverse=True)
    cav = float(sum(voids[:bodies]))
    return {
        "cavity_volume": cav,
        "cast_volume": float(cast_volume),
        "relative_difference": abs(cav - cast_volume) / cast_volume if cast_volume > 0 else None,
        "trapped_gaps": max(0, len(voids) - bodies),
        "trapped_gap_volume": float(sum(voids[bodies:])),
    }


def shell_volumes(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(k,) float64: signed volume of each edge-connected shell of a closed surface
    (negative for the boundary of a void)."""
    if len(F) == 0:
        return np.zeros(0)
    g = face_graph(F)
    k, comp = connected_components(len(F), g.dual_i, g.dual_j)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return np.bincount(comp, weights=np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0, minlength=k)


def to_manifold(s: Solid, precise: bool = False):
    """The solid as a manifold3d Manifold: float32 vertices, or float64 with
    ``precise`` (carving: a carved face then lies on the cutting solid to
    rounding, not to float32's 1e-7)."""
    import manifold3d as m3d

    if precise:
        return m3d.Manifold(m3d.Mesh64(vert_properties=np.ascontiguousarray(s.V, dtype=np.float64),
                                       tri_verts=np.ascontiguousarray(s.F, dtype=np.uint64)))
    mesh = m3d.Mesh(
        vert_properties=np.ascontiguousarray(s.V, dtype=np.float32),
        tri_verts=np.ascontiguousarray(s.F, dtype=np.uint32),
    )
    return m3d.Manifold(mesh)


def from_manifold(m) -> Solid:
    """A manifold3d Manifold as a Solid (float64 vertices, copied)."""
    mesh = m.to_mesh64()
    return Solid(np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3].copy(),
                 np.asarray(mesh.tri_verts, dtype=np.int64).copy())


def overlap_volumes(man: list, min_volume: float, mold: np.ndarray | None = None,
                    only: np.ndarray | None = None) -> list[dict]:
    """``{"pieces": [i, j], "volume": v}`` for every pair of manifolds whose
    intersection exceeds ``min_volume``; pairs with disjoint bounding boxes
    are skipped (their intersection is empty), and so are pairs of different
    molds when ``mold`` ((k,) int64, :mod:`mold.molds`) is given, and pairs
    of which neither piece is in ``only`` ((k,) bool) when given."""
    box = np.array([m.bounding_box() for m in man]).reshape(-1, 6)
    mold = np.zeros(len(man), dtype=np.int64) if mold is None else mold
    out = []
    for i in range(len(man)):
        for j in range(i + 1, len(man)):
            if mold[i] != mold[j] or (box[i, :3] > box[j, 3:]).any() or (box[j, :3] > box[i, 3:]).any():
                continue
            if only is not None and not (only[i] or only[j]):
                continue
            v = float((man[i] ^ man[j]).volume())
            if v > min_volume:
                out.append({"pieces": [i, j], "volume": v})
    return out


def solid_checks(s: Solid) -> dict:
    """Watertightness (every edge has two faces, consistently) and volume."""
    he = np.concatenate([s.F[:, [0, 1]], s.F[:, [1, 2]], s.F[:, [2, 0]]])
    n = len(s.V)
    key = he[:, 0] * n + he[:, 1]
    rev = he[:, 1] * n + he[:, 0]
    sk = np.sort(key)
    watertight = bool(np.all(sk[1:] != sk[:-1]) and np.all(_contains(key, rev, sk)))
    return {"watertight": watertight, "volume": signed_volume(s.V, s.F)}


def removal_analysis(
    pieces: list[Solid],
    directions: np.ndarray,
    cast: Solid | None,
    eps: float,
    max_points: int = 4000,
    rng=None,
    known_blockers: np.ndarray | None = None,
) -> list[dict]:
    """Blockers of every piece and a removal order.

    ``known_blockers`` (k, 2) int64 rows (a, b) add "b blocks a" found
    exactly elsewhere (contact walls against Eq. 4), which sampled rays can
    miss on narrow walls.

    Returns
    -------
    list of dict
        Per piece: ``blocked_by_cast``, ``blocked_by`` (piece ids),
        ``removable`` (within the order found), ``order`` (position or None).
    """
    rng = np.random.default_rng(0) if rng is None else rng

    def pts(s: Solid) -> np.ndarray:
        # face centroids moved 10 eps inside the solid: a point on a shared
        # contact wall must be tested from within its own piece
        N, _ = face_normals_areas(s.V, s.F)
        P = s.V[s.F].mean(1) - 10 * eps * N
        if len(P) > max_points:
            P = P[rng.choice(len(P), max_points, replace=False)]
        return P

    from segment.ambient import RayCaster

    samples = [pts(p) for p in pieces]
    casters = [RayCaster(p.V, p.F) for p in pieces]  # one BVH per solid, reused by every query
    cast_samples = pts(cast) if cast is not None else None
    cast_caster = RayCaster(cast.V, cast.F) if cast is not None else None

    def hits(caster, origins, d) -> bool:
        if len(origins) == 0:
            return False
        D = np.broadcast_to(d / np.linalg.norm(d), origins.shape)
        return bool(caster.any_hit(origins, D, tmin=eps, enter_only=True).any())

    k = len(pieces)
    blocked: list[set[int]] = [set() for _ in range(k)]
    by_cast = [False] * k
    for i in range(k):
        d = np.asarray(directions[i], dtype=np.float64)
        for j in range(k):
            if i != j and (hits(casters[j], samples[i], d) or hits(casters[i], samples[j], -d)):
                blocked[i].add(j)
        if cast is not None:
            by_cast[i] = hits(cast_caster, samples[i], d) or hits(casters[i], cast_samples, -d)
    if known_blockers is not None:
        for a, b in np.asarray(known_blockers, dtype=np.int64).reshape(-1, 2):
            blocked[int(a)].add(int(b))
    order: list[int] = []
    removed: set[int] = set()
    progress = True
    while progress:
        progress = False
        for i in range(k):
            if i in removed or by_cast[i]:
                continue
            if blocked[i] <= removed:
                order.append(i)
                removed.add(i)
                progress = True
    return [
        {
            "piece": i,
            "removable": i in removed,
            "order": order.index(i) if i in removed else None,
            "blocked_by_cast": by_cast[i],
            "blocked_by": sorted(blocked[i]),
        }
        for i in range(k)
    ]


def machine_transform(tool_axis: np.ndarray, V: np.ndarray, x_axis: np.ndarray | None = None) -> np.ndarray:
    """4x4 transform that takes ``tool_axis`` to +Z and the stock's min corner to 0.

    ``x_axis`` (orthogonal to the tool axis, e.g. a build frame's first
    principal direction) fixes the machine X; default any orthogonal axis.
    """
    z = tool_axis / np.linalg.norm(tool_axis)
    if x_axis is not None and np.linalg.norm(np.cross(x_axis, z)) > 1e-6:
        x = x_axis - (x_axis @ z) * z
    else:
        a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(a, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: new axes
    W = V @ R.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -W.min(0)
    return T
