"""Exact removability of mold pieces by translation (Sec. 3.4, 9.1).

Solid A pulled along d collides with solid B exactly when some face of A
that leads the motion (outward normal n with n . d > 0) and some face of B
that faces it (n . d < 0) overlap with positive area in projection along d,
and somewhere over that overlap B's face lies ahead of A's (or on it):
then A's material, just behind its face, is pushed into B's, just behind
its own. Touching at a point or along a line of the overlap while B lies
behind A elsewhere is no collision. The test runs over every such face pair (a uniform grid on the
projected boxes as broad phase, triangle clipping as narrow phase), so it
is exact for closed, outward-oriented solids up to two tolerances: an
overlap must exceed ``area_tol`` (touching along an edge is no collision)
and a face counts as leading when n . d exceeds ``dot_tol`` (a wall
parallel to d slides). Coincident opposite faces where A's face leads
count as blocking: a contact wall tilted into the neighbour keeps A in.
Unlike sampled rays it cannot miss a thin blocker.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from segment.geometry import bucket_boxes, face_normals_areas, projection_frame


@dataclass(frozen=True)
class Blocking:
    """Whether A is blocked by B along d, and where.

    Attributes
    ----------
    blocked : bool
    point : (3,) float64 or None
        A point of A's leading face over the overlap where B is hit.
    """

    blocked: bool
    point: np.ndarray | None


@nb.njit(cache=True)
def _clip(poly, n, a, b):
    """Clip polygon ``poly[:n]`` (2D, counter-clockwise) by the half plane left of a -> b."""
    out = np.empty((n + 3, 2))
    k = 0
    ex, ey = b[0] - a[0], b[1] - a[1]
    for i in range(n):
        p, q = poly[i], poly[(i + 1) % n]
        sp = ex * (p[1] - a[1]) - ey * (p[0] - a[0])
        sq = ex * (q[1] - a[1]) - ey * (q[0] - a[0])
        if sp >= 0:
            out[k] = p
            k += 1
        if (sp >= 0) != (sq >= 0):
            t = sp / (sp - sq)
            out[k, 0] = p[0] + t * (q[0] - p[0])
            out[k, 1] = p[1] + t * (q[1] - p[1])
            k += 1
    return out, k


@nb.njit(cache=True)
def _height(T, h, x, y):
    """Height at (x, y) of the plane through the 2D triangle T (3, 2) with corner heights h."""
    d = (T[1, 0] - T[0, 0]) * (T[2, 1] - T[0, 1]) - (T[2, 0] - T[0, 0]) * (T[1, 1] - T[0, 1])
    l1 = ((x - T[0, 0]) * (T[2, 1] - T[0, 1]) - (T[2, 0] - T[0, 0]) * (y - T[0, 1])) / d
    l2 = ((T[1, 0] - T[0, 0]) * (y - T[0, 1]) - (x - T[0, 0]) * (T[1, 1] - T[0, 1])) / d
    return h[0] + l1 * (h[1] - h[0]) + l2 * (h[2] - h[0])


@nb.njit(cache=True)
def _cell(x, lo, cell, n):
    """Grid index of coordinate x, clamped to [0, n)."""
    return min(max(int((x - lo) / cell), 0), n - 1)


@nb.njit(cache=True, nogil=True)
def _first_block(TA, HA, TB, HB, cell, area_tol, h_tol):
    """Index (a, b, vertex x, vertex y) of a blocking face pair, or a < 0.

    TA (p, 3, 2) / HA (p, 3): A's leading faces, counter-clockwise in 2D;
    TB / HB: B's facing faces, also counter-clockwise. Broad phase: B's
    boxes hashed into a grid of square cells of side ``cell``.
    """
    # only the common part of both boxes can hold an overlap
    lo = np.empty(2)
    hi = np.empty(2)
    for k in range(2):
        lo[k] = max(TA[:, :, k].min(), TB[:, :, k].min())
        hi[k] = min(TA[:, :, k].max(), TB[:, :, k].max())
        if hi[k] < lo[k]:
            return -1, -1, 0.0, 0.0
    nx = min(int((hi[0] - lo[0]) / cell) + 1, 1024)
    ny = min(int((hi[1] - lo[1]) / cell) + 1, 1024)
    nb_ = TB.shape[0]
    bx0 = np.empty(nb_, dtype=np.int64)
    bx1 = np.empty(nb_, dtype=np.int64)
    by0 = np.empty(nb_, dtype=np.int64)
    by1 = np.empty(nb_, dtype=np.int64)
    for j in range(nb_):
        bx0[j] = _cell(TB[j, :, 0].min(), lo[0], cell, nx)
        bx1[j] = _cell(TB[j, :, 0].max(), lo[0], cell, nx)
        by0[j] = _cell(TB[j, :, 1].min(), lo[1], cell, ny)
        by1[j] = _cell(TB[j, :, 1].max(), lo[1], cell, ny)
    counts, items = bucket_boxes(bx0, bx1, by0, by1, np.ones(nb_, dtype=np.bool_), nx, ny)
    stamp = np.full(nb_, -1, dtype=np.int64)
    poly = np.empty((9, 2))
    for i in range(TA.shape[0]):
        if TA[i, :, 0].max() < lo[0] or TA[i, :, 0].min() > hi[0] or TA[i, :, 1].max() < lo[1] \
                or TA[i, :, 1].min() > hi[1]:
            continue
        ax0 = _cell(TA[i, :, 0].min(), lo[0], cell, nx)
        ax1 = _cell(TA[i, :, 0].max(), lo[0], cell, nx)
        ay0 = _cell(TA[i, :, 1].min(), lo[1], cell, ny)
        ay1 = _cell(TA[i, :, 1].max(), lo[1], cell, ny)
        for cx in range(ax0, ax1 + 1):
            for cy in range(ay0, ay1 + 1):
                c = cy * nx + cx
                for q in range(counts[c], counts[c + 1]):
                    j = items[q]
                    if stamp[j] == i:
                        continue
                    stamp[j] = i
                    for t in range(3):
                        poly[t] = TA[i, t]
                    n = 3
                    for e in range(3):
                        if n == 0:
                            break
                        out, n = _clip(poly, n, TB[j, e], TB[j, (e + 1) % 3])
                        for t in range(n):
                            poly[t] = out[t]
                    if n < 3:
                        continue
                    area = 0.0
                    for t in range(n):
                        p, r = poly[t], poly[(t + 1) % n]
                        area += p[0] * r[1] - p[1] * r[0]
                    if 0.5 * area <= area_tol:
                        continue
                    # the heights are affine over the convex overlap: its vertices bound
                    # them. Blocked where B is strictly ahead somewhere, or where the two
                    # faces coincide over the whole overlap (A's face leads into B's).
                    mx, mn, at = -np.inf, np.inf, 0
                    for t in range(n):
                        x, y = poly[t, 0], poly[t, 1]
                        g = _height(TB[j], HB[j], x, y) - _height(TA[i], HA[i], x, y)
                        if g > mx:
                            mx, at = g, t
                        mn = min(mn, g)
                    if mx > h_tol or mn >= -h_tol:
                        return i, j, poly[at, 0], poly[at, 1]
    return -1, -1, 0.0, 0.0


@dataclass(frozen=True)
class Faces:
    """A solid's faces as the removal test reads them: V (n, 3) float64,
    F (m, 3) int64 and unit outward normals N (m, 3) float64."""

    V: np.ndarray
    F: np.ndarray
    N: np.ndarray


def prepared(V: np.ndarray, F: np.ndarray) -> Faces:
    """:class:`Faces` of (V, F), normals computed once for every direction tested."""
    N, _ = face_normals_areas(V, F)
    return Faces(V, F, N)


@dataclass(frozen=True)
class Projected:
    """The faces of a solid leading (or facing) one direction, projected.

    Attributes
    ----------
    T : (p, 3, 2) float64
        Corners in the plane across d, counter-clockwise.
    H : (p, 3) float64
        Their heights along d.
    box : (2, 2) float64
        lo, hi of ``T`` (infinite when empty).
    low, high : float
        Least and greatest height.
    """

    T: np.ndarray
    H: np.ndarray
    box: np.ndarray = field(init=False)
    low: float = field(init=False)
    high: float = field(init=False)

    def __post_init__(self) -> None:
        empty = len(self.H) == 0
        box = (np.array([[np.inf, np.inf], [-np.inf, -np.inf]]) if empty
               else np.stack([self.T.min(axis=(0, 1)), self.T.max(axis=(0, 1))]))
        object.__setattr__(self, "box", box)
        object.__setattr__(self, "low", np.inf if empty else float(self.H.min()))
        object.__setattr__(self, "high", -np.inf if empty else float(self.H.max()))


@nb.njit(cache=True, nogil=True)
def _select(Q, F, N, d, sign, dot_tol, lo0, lo1, hi0, hi1, hlo, hhi):
    """Faces with sign * (n . d) > dot_tol whose projected box meets [lo, hi] and
    whose height range meets [hlo, hhi]; Q (n, 3) are the vertices in the frame."""
    keep = np.empty(F.shape[0], dtype=np.int64)
    k = 0
    for f in range(F.shape[0]):
        if sign * (N[f, 0] * d[0] + N[f, 1] * d[1] + N[f, 2] * d[2]) <= dot_tol:
            continue
        a, b, c = F[f, 0], F[f, 1], F[f, 2]
        if max(Q[a, 0], Q[b, 0], Q[c, 0]) < lo0 or min(Q[a, 0], Q[b, 0], Q[c, 0]) > hi0:
            continue
        if max(Q[a, 1], Q[b, 1], Q[c, 1]) < lo1 or min(Q[a, 1], Q[b, 1], Q[c, 1]) > hi1:
            continue
        if max(Q[a, 2], Q[b, 2], Q[c, 2]) < hlo or min(Q[a, 2], Q[b, 2], Q[c, 2]) > hhi:
            continue
        keep[k] = f
        k += 1
    return keep[:k]


def project(P: Faces, R: np.ndarray, sign: float, dot_tol: float, box: np.ndarray | None = None,
            heights: tuple[float, float] = (-np.inf, np.inf)) -> Projected:
    """Faces of ``P`` with sign * (n . d) > dot_tol in the frame R (rows u, v, d),
    optionally only those meeting ``box`` ((2, 2): lo, hi in the plane) and the
    height range ``heights``."""
    lo, hi = (np.full(2, -np.inf), np.full(2, np.inf)) if box is None else box
    Q = P.V @ R.T
    Fk = P.F[_select(Q, P.F, P.N, R[2], float(sign), float(dot_tol), lo[0], lo[1], hi[0], hi[1], *heights)]
    if sign < 0:  # facing -d: clockwise seen along d; flip to counter-clockwise
        Fk = Fk[:, ::-1]
    Qk = Q[Fk]
    return Projected(np.ascontiguousarray(Qk[:, :, :2]), np.ascontiguousarray(Qk[:, :, 2]))


def _near(A: Projected, B: Projected, h_tol: float) -> tuple[Projected, Projected]:
    """The faces of A and B that can take part in a blocking pair: B's not wholly
    behind all of A's, A's not wholly ahead of all of B's, each within the
    other's projected box. Exact: a dropped face has no pair that blocks."""
    for _ in range(2):
        if len(A.H) == 0 or len(B.H) == 0:
            break
        lo, hi = A.box
        kb = (B.H.max(1) >= A.low - h_tol) & (B.T.max(1) >= lo).all(1) & (B.T.min(1) <= hi).all(1)
        B = Projected(B.T[kb], B.H[kb])
        if len(B.H) == 0:
            break
        lo, hi = B.box
        ka = (A.H.min(1) <= B.high + h_tol) & (A.T.max(1) >= lo).all(1) & (A.T.min(1) <= hi).all(1)
        A = Projected(A.T[ka], A.H[ka])
    return A, B


def _facing(A: Projected, P: Faces, R: np.ndarray, dot_tol: float, h_tol: float) -> Projected:
    """The faces of solid ``P`` facing the pulled faces ``A`` that can block them."""
    if len(A.H) == 0:
        return Projected(np.empty((0, 3, 2)), np.empty((0, 3)))
    return project(P, R, -1.0, dot_tol, A.box, (A.low - h_tol, np.inf))


def blocked_by(VA: np.ndarray, FA: np.ndarray, VB: np.ndarray, FB: np.ndarray, d: np.ndarray,
               scale: float, dot_tol: float = 1e-6, area_rel: float = 1e-12, h_rel: float = 1e-9) -> Blocking:
    """Whether solid A, pulled along ``d``, collides with solid B (see the module docstring).

    Parameters
    ----------
    VA, VB : (n, 3) float64
        Vertices of the two closed, outward-oriented solids.
    FA, FB : (m, 3) int64
        Their faces.
    d : (3,) float64
        Unit pull direction of A.
    scale : float
        Length scale of the scene (bbox diagonal): the overlap area tolerance
        is ``area_rel * scale**2``, the height tolerance ``h_rel * scale``.
    dot_tol : float
        A face leads (or faces A) when |n . d| exceeds this.

    Returns
    -------
    Blocking
    """
    R = frame(d)
    A = project(prepared(VA, FA), R, 1.0, dot_tol)
    B = _facing(A, prepared(VB, FB), R, dot_tol, h_rel * scale)
    return blocked_projected(A, B, R, scale, area_rel, h_rel)


def frame(d: np.ndarray) -> np.ndarray:
    """(3, 3) rows u, v, d of the pull direction ``d`` (normalised)."""
    d = np.asarray(d, dtype=np.float64) / np.linalg.norm(d)
    return np.vstack([projection_frame(d), d])


def blocked_projected(A: Projected, B: Projected, R: np.ndarray, scale: float, area_rel: float = 1e-12,
                      h_rel: float = 1e-9) -> Blocking:
    """:func:`blocked_by` of A's leading and B's facing faces, projected in frame R."""
    A, B = _near(A, B, h_rel * scale)
    if len(A.H) == 0 or len(B.H) == 0:
        return Blocking(False, None)
    span = max(float(np.ptp(A.T.reshape(-1, 2), axis=0).max()), float(np.ptp(B.T.reshape(-1, 2), axis=0).max()),
               1e-300)
    cell = max(span / max(1.0, np.sqrt(len(B.T))), span * 1e-6)
    i, _, x, y = _first_block(A.T, A.H, B.T, B.H, cell, area_rel * scale**2, h_rel * scale)
    if i < 0:
        return Blocking(False, None)
    # the point of A's face over (x, y), back in world coordinates
    h = _height(A.T[i], A.H[i], x, y)
    return Blocking(True, np.array([x, y, h]) @ R)


@dataclass
class RemovalTable:
    """Who is in whose way, and an order in which the pieces come out.

    Attributes
    ----------
    blocked : (k, k) bool
        ``blocked[a, b]``: piece b is in the way of piece a pulled along its direction.
    by_cast : (k,) bool
        The cast is in the way of the piece.
    order : list of int
        Pieces removed in turn, each along its direction while the cast and
        the pieces still in place stay; those missing cannot be removed.
    contacts : dict of int to list of dict
        Per blocked piece: ``{"by": "piece b" or "cast", "point": [x, y, z]}``.
    """

    blocked: np.ndarray
    by_cast: np.ndarray
    order: list[int]
    contacts: dict[int, list]


def removal_order(blocked: np.ndarray, by_cast: np.ndarray) -> list[int]:
    """Pieces in an order in which each leaves along its direction (see :class:`RemovalTable`)."""
    k = len(by_cast)
    removed: list[int] = []
    left = set(range(k))
    progress = True
    while progress:
        progress = False
        for a in sorted(left):
            if not by_cast[a] and not any(blocked[a, b] for b in left if b != a):
                removed.append(a)
                left.discard(a)
                progress = True
    return removed


def cast_faces(cast_V: np.ndarray, cast_F: np.ndarray, cast_closed: bool,
               face_mold: np.ndarray | None = None) -> dict[int, Faces]:
    """The cast's :class:`Faces` per mold, as :func:`removal_table` tests pieces
    against them: an open cast with both sides of its faces.

    Parameters
    ----------
    cast_V : (n, 3) float64
    cast_F : (m, 3) int64
    cast_closed : bool
    face_mold : (m,) int64, optional
        Mold of each face (:mod:`mold.molds`; None: one mold, 0).
    """
    face_mold = np.zeros(len(cast_F), np.int64) if face_mold is None else face_mold
    faces = cast_F if cast_closed else np.concatenate([cast_F, cast_F[:, ::-1]])
    mold = face_mold if cast_closed else np.concatenate([face_mold, face_mold])
    return {int(g): prepared(cast_V, faces[mold == g]) for g in np.unique(mold)}


def removal_table(solids: list, directions: np.ndarray, cast_V: np.ndarray, cast_F: np.ndarray, cast_closed: bool,
                  scale: float, overlapping: list[list[int]] | None = None,
                  molds: tuple[np.ndarray, np.ndarray] | None = None, workers: int = 2,
                  casts: dict[int, Faces] | None = None, before: RemovalTable | None = None,
                  same: np.ndarray | None = None, **tol) -> RemovalTable:
    """Exact blocking between every ordered pair of pieces and with the cast, and a removal order.

    Parameters
    ----------
    solids : list of mold.pieces.Solid
        Closed, outward pieces.
    directions : (k, 3) float64
        Pull direction of each piece.
    cast_V, cast_F : arrays
        The cast surface; an open one blocks with either side of its faces.
    cast_closed : bool
    scale : float
        The scene's length scale (bbox diagonal), for the tolerances.
    overlapping : list of [a, b], optional
        Pairs that already overlap: they count as blocking each other.
    molds : ((k,) int64, (m,) int64), optional
        Mold of each piece and of each cast face (:mod:`mold.molds`): a piece
        is tested only against the pieces and the cast faces of its own mold.
    workers : int
        Threads testing the pieces (default 2); the table does not depend on it.
    casts : dict, optional
        :func:`cast_faces` of ``cast_V, cast_F, cast_closed`` and the faces'
        molds, when already made (several tables of one cast).
    before : RemovalTable, optional
        The table of the same scene with the pieces flagged in ``same`` as
        they are now: only the pairs with a changed piece are tested again
        (the result equals a full table's).
    same : (k,) bool, optional
        With ``before``: the pieces unchanged since it.
    **tol
        ``dot_tol``, ``area_rel``, ``h_rel`` of :func:`blocked_by`.
    """
    k = len(solids)
    blocked = np.zeros((k, k), dtype=bool)
    for a, b in overlapping or []:
        blocked[a, b] = blocked[b, a] = True
    kept = np.zeros(k, dtype=bool) if before is None or same is None else np.asarray(same, dtype=bool)
    dot_tol = tol.pop("dot_tol", 1e-6)
    h_tol = tol.get("h_rel", 1e-9) * scale
    mold, face_mold = molds if molds is not None else (np.zeros(k, dtype=np.int64), np.zeros(len(cast_F), np.int64))
    faces = [prepared(p.V, p.F) for p in solids]
    if casts is None:
        casts = cast_faces(cast_V, cast_F, cast_closed, face_mold)

    def row(a: int) -> tuple[np.ndarray, bool, list]:
        """Piece a's blockers (its row of ``blocked``), the cast's verdict, contacts."""
        if kept[a]:  # against the unchanged pieces as before; only the changed ones are tested
            assert before is not None
            out = blocked[a] | (before.blocked[a] & kept)
            contact = [c for c in before.contacts.get(a, []) if c["by"] == "cast" or kept[int(c["by"][6:])]]
            if kept.all():
                return out, bool(before.by_cast[a]), contact
        else:
            out, contact = blocked[a].copy(), []
        R = frame(directions[a])
        A = project(faces[a], R, 1.0, dot_tol)
        for b in range(k):
            if a != b and mold[a] == mold[b] and not out[b] and not (kept[a] and kept[b]):
                r = blocked_projected(A, _facing(A, faces[b], R, dot_tol, h_tol), R, scale, **tol)
                out[b] = r.blocked
                if r.blocked:
                    contact.append({"by": f"piece {b}", "point": r.point.tolist()})
        if kept[a]:  # in a full row's order: the pieces by number, then the cast
            assert before is not None
            contact.sort(key=lambda c: (c["by"] == "cast", int(c["by"][6:]) if c["by"] != "cast" else 0))
            return out, bool(before.by_cast[a]), contact
        cast = casts.get(int(mold[a]))
        if cast is None:  # a mold without cast faces: nothing of the cast in the way
            return out, False, contact
        r = blocked_projected(A, _facing(A, cast, R, dot_tol, h_tol), R, scale, **tol)
        if r.blocked:
            contact.append({"by": "cast", "point": r.point.tolist()})
        return out, r.blocked, contact

    # the rows are independent, and their kernels and products release the GIL
    with ThreadPoolExecutor(max(1, min(workers, k))) as ex:
        rows = list(ex.map(row, range(k)))
    by_cast = np.zeros(k, dtype=bool)
    contacts: dict[int, list] = {}
    for a, (out, cast_blocks, contact) in enumerate(rows):
        blocked[a], by_cast[a] = out, cast_blocks
        if contact:
            contacts[a] = contact
    return RemovalTable(blocked, by_cast, removal_order(blocked, by_cast), contacts)
