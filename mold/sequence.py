"""Carve mold pieces along a removal order (Sec. 8.1, 9.1; not in the paper).

Piece k pulled along d_k sweeps its path R_k: every point of the piece
translated by t d_k, t >= 0. For a piece built as a sweep of its patch and
contact walls along d_k, R_k is the same patch swept to infinity (a far
plane). Given an order in which the pieces are taken off, piece j can be
pulled after the pieces before it whenever it does not reach into the
paths of those taken off earlier: so each later piece that blocks k gives up
``P_j ∩ R_k`` (manifold3d booleans). The result has no overlaps and every
piece leaves in that order by construction, whatever blocking there was
between the pieces; what carving cannot change is a piece blocked by the
cast itself (its segment is not globally accessible), so those come last
and carve nothing.

Carving keeps a piece's cavity surface: R_k meets the cast only where k is
blocked by the cast, and a wall satisfying Eq. 4 moves away from the
neighbour it seals. A carve that would split a piece into several parts
holding its patch is not made; floating parts (no patch vertex) go.

The order: a piece none of the remaining pieces block goes next; when every
remaining piece is blocked by another (a cycle, or two pieces that overlap),
the one whose path takes the least volume from the remaining ones goes next
(relative to each carved piece's volume). Every result is checked again from
the solids by the caller (overlaps, removal, cavity).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from deform.deviation import distances_to_surface
from mold.pieces import OVERLAP_TOLERANCE, Solid, from_manifold, to_manifold
from segment.geometry import connected_components, face_normals_areas

#: Pieces and paths of at most this many faces together get the exact cost
#: in the carving order (a boolean); larger ones a bounding-box estimate.
EXACT_COST_FACES = 100_000

#: Area of the cavity surface or of a wall, relative to the cast's bbox
#: diagonal squared, that a carve may take off (touching along a line only).
CUT_AREA = 1e-10


@dataclass(frozen=True)
class Sequence:
    """Pieces carved along a removal order.

    Attributes
    ----------
    solids : list of Solid
        One per piece; carved ones are new solids, the rest the input's.
    order : list of int
        The order used (every piece once; pieces blocked by the cast last).
    carved : list of dict
        ``{"piece": j, "by": k, "volume": v}``: j gave up volume v to k's path.
    refused : list of dict
        ``{"piece": j, "by": k, "reason": ...}``: carves not made.
    """

    solids: list[Solid]
    order: list[int]
    carved: list
    refused: list


def carving_order(blocked: np.ndarray, by_cast: np.ndarray, cost: Callable[[int, int], float]) -> list[int]:
    """A removal order that breaks the blocking cycles at the cheapest piece.

    Parameters
    ----------
    blocked : (k, k) bool
        ``blocked[a, b]``: piece b is in the way of piece a.
    by_cast : (k,) bool
        The cast is in the way of the piece (such pieces go last).
    cost : callable
        ``cost(a, b)``: what b would lose to a's path; asked only for the
        pairs of a cycle.

    Returns
    -------
    list of int
    """
    k = len(by_cast)
    left = [a for a in range(k) if not by_cast[a]]
    order: list[int] = []
    while left:
        rest = np.array(left)
        stuck = blocked[np.ix_(rest, rest)].copy()
        np.fill_diagonal(stuck, False)
        free = rest[~stuck.any(axis=1)]
        if len(free):
            a = int(free[0])
        else:
            price = [sum(cost(int(a), int(b)) for b in rest[stuck[i]]) for i, a in enumerate(rest)]
            a = int(rest[int(np.argmin(price))])
        order.append(a)
        left.remove(a)
    return order + [a for a in range(k) if by_cast[a]]


def _patch_part(cut, anchors: np.ndarray, tol: float):
    """The part of a carved manifold that holds the patch, or None when
    several parts hold substantial pieces of it."""
    if not cut.num_vert():
        return None
    T = np.asarray(cut.to_mesh64().tri_verts, dtype=np.int64)
    n, _ = connected_components(cut.num_vert(), T.ravel(), np.roll(T, 1, axis=1).ravel())
    if n == 1:  # the common case, without manifold3d's (slower) decompose
        return cut
    parts = cut.decompose()
    tree = cKDTree(anchors)
    held = []
    for p in parts:
        P = np.asarray(p.to_mesh64().vert_properties, dtype=np.float64)[:, :3]
        held.append(int((tree.query(P, distance_upper_bound=tol)[0] <= tol).sum()))
    best = int(np.argmax(held))
    if sum(held) - held[best] > max(2, 0.05 * held[best]):
        return None
    return parts[best]


def _cut_area(chunk, patch: Solid, tol: float) -> float:
    """Area of the faces of ``chunk`` (a Manifold) lying on the patch: what a
    carve would take off the cavity surface or a contact wall."""
    mesh = chunk.to_mesh64()
    P = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    T = np.asarray(mesh.tri_verts, dtype=np.int64)
    if len(T) == 0:
        return 0.0
    # only faces whose corners all lie within an edge of a patch vertex can lie on it
    E = patch.V[patch.F]
    reach = float(np.linalg.norm(E - np.roll(E, 1, axis=1), axis=2).max()) + tol
    near = cKDTree(patch.V).query(P, distance_upper_bound=reach)[0] <= reach
    T = T[near[T].all(1)]
    if len(T) == 0:
        return 0.0
    U, Tl = np.unique(T, return_inverse=True)
    Tl = Tl.reshape(-1, 3)
    d = distances_to_surface(np.concatenate([P[U], P[T].mean(1)]), patch.V, patch.F, levels=1)
    on = (d[: len(U)][Tl].max(1) <= tol) & (d[len(U):] <= tol)
    _, A = face_normals_areas(P, T[on])
    return float(A.sum())


def _carve(cut, path, patch: Solid, diag: float):
    """``(carved manifold, lost volume)``, or ``(None, reason)`` when the carve is not
    made (``(None, None)``: the path only touches the piece)."""
    tol = 1e-5 * diag
    chunk = cut ^ path
    lost = float(chunk.volume())
    if lost <= OVERLAP_TOLERANCE * diag**3:
        return None, None
    if _cut_area(chunk, patch, tol) > CUT_AREA * diag**2:
        return None, "the carve would cut the cavity or a wall"
    trial = _patch_part(cut - path, patch.V, tol)
    if trial is None:
        return None, "the carve would split the piece"
    return trial, lost


def carve_sequence(solids: list[Solid], paths: list[Solid], patches: list[Solid], blocked: np.ndarray,
                   by_cast: np.ndarray, diag: float, accept: Callable[[list[Solid]], bool] | None = None
                   ) -> Sequence:
    """Carve each piece by the paths of the pieces it blocks that leave before it.

    Parameters
    ----------
    solids : list of Solid
        Closed, outward pieces.
    paths : list of Solid
        Per piece, its path R_k (closed, outward; its sweep to a far plane).
    patches : list of Solid
        Per piece, its patch: cavity faces and contact walls (not closed).
        A carve must not cut it (the cavity would leak), and a carved
        piece keeps the part that holds it.
    blocked : (k, k) bool
        ``blocked[a, b]``: b is in the way of a (overlaps included).
    by_cast : (k,) bool
    diag : float
        The cast's bbox diagonal (tolerances).
    accept : callable, optional
        ``accept(solids)``: False undoes a piece's carves (the caller's check
        that the pieces still enclose the cast; a carve can open it where
        three pieces meet). The carves of a refused piece are then tried
        one at a time.

    Returns
    -------
    Sequence
    """
    k = len(solids)
    man: dict[int, object] = {}
    path: dict[int, object] = {}

    def piece(b: int):
        if b not in man:
            man[b] = to_manifold(solids[b], precise=True)
        return man[b]

    def path_of(a: int):
        if a not in path:
            path[a] = to_manifold(paths[a], precise=True)
        return path[a]

    def cost(a: int, b: int) -> float:
        """The share of b's volume a's path takes: exact for small pieces; for
        large ones the share of b's bounding box inside the path's box (an exact
        boolean per pair of a cycle took most of the carving's time there)."""
        if len(solids[b].F) + len(paths[a].F) <= EXACT_COST_FACES:
            return (path_of(a) ^ piece(b)).volume() / max(piece(b).volume(), 1e-300)
        lo, hi = boxes[b]
        plo, phi = boxes[k + a]
        inter = np.clip(np.minimum(hi, phi) - np.maximum(lo, plo), 0.0, None).prod()
        return float(inter / max(np.prod(hi - lo), 1e-300))

    boxes = [(s.V.min(0), s.V.max(0)) for s in list(solids) + list(paths)]

    order = carving_order(blocked, by_cast, functools.cache(cost))
    pos = np.empty(k, dtype=np.int64)
    pos[order] = np.arange(k)
    out = list(solids)
    carved: list[dict] = []
    refused: list[dict] = []
    for b in order:  # b gives up what the earlier pieces' paths need
        by = [a for a in order[: pos[b]] if blocked[a, b] and not by_cast[a]]
        if not by:
            continue
        todo = [path_of(a) for a in by]
        cut, made = _carve_all(piece(b), todo, patches[b], diag)
        if _any_made(made) and accept is not None and not accept(out[:b] + [from_manifold(cut)] + out[b + 1:]):
            check: Callable[[list[Solid]], bool] = accept

            def keep(c, b: int = b, out: list[Solid] = out, check=check) -> bool:
                return check(out[:b] + [from_manifold(c)] + out[b + 1:])

            cut, made = _carve_all(piece(b), todo, patches[b], diag, keep)  # one carve at a time, each checked
        if _any_made(made):
            out = out[:b] + [from_manifold(cut)] + out[b + 1:]
        for a, m in zip(by, made, strict=True):
            if isinstance(m, float):
                carved.append({"piece": int(b), "by": int(a), "volume": m})
            elif m is not None:  # None: they only touch, nothing to carve
                refused.append({"piece": int(b), "by": int(a), "reason": m})
    return Sequence(out, order, carved, refused)


def _any_made(made: list) -> bool:
    return any(isinstance(m, float) for m in made)


def _carve_all(cut, paths: list, patch: Solid, diag: float,
               keep: Callable[[object], bool] | None = None) -> tuple:
    """Carve ``cut`` by each path in turn: the result and, per path, the lost
    volume (float), the reason it was not carved (str) or None (they only
    touch). ``keep(carved)`` False undoes that carve."""
    made: list = []
    for p in paths:
        c, v = _carve(cut, p, patch, diag)
        if c is not None and keep is not None and not keep(c):
            c, v = None, "the carve would open the cavity"
        if c is not None:
            cut = c
        made.append(v)
    return cut, made
