"""Flanges with bolt holes and registration keys between mold pieces (not in Herholz et al. 2015).

Neighbouring pieces a and b touch along the contact wall of their seam
(Sec. 3.1, 8.1), a ribbon too narrow to hold anything. At points spread
along the seam, a flange continues that wall outward from its rim: a pair
of flat lugs, one on each piece, meeting in the wall's plane. A bolt
through both holds the mold shut; a pin on one lug in a socket of the other,
with a clearance, locates the pieces against each other.

Removal: of the two, the piece f that comes out first (the removal order of
:mod:`mold.removal`) moves along d_f while g stays. The lugs meet in the
wall's plane, whose normal m from f into g has ``d_f . m <= 0`` (Eq. 4), so
f's lug slides off g's; the pin sits on g with its axis along d_f, so f's
socket slides off the pin. A pin thus asks nothing of the order that it does
not already give. What can still break removal is a lug or pin in the way of
a third piece, or blocked by one or by the cast: each is kept only where
every piece leaving before its own misses it and it misses every piece
leaving after (:func:`mold.removal.blocked_by`). The finished pieces are
tested again (:func:`mold.removal.removal_table`); the flanges and keys of
pieces that no longer come out are taken back, and so is every flange or key
after which a mold no longer seals its cavity (:func:`mold.pieces.cavity_check`).

Where no flange fits, keys go where the two pieces touch (:mod:`mold.keys`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mold.keys import KEY_MIN_ANGLE_DEG, Key, KeyOptions, contact, cylinder, key_at, key_solids, meets, spread
from mold.molds import MoldGroups, mold_casts
from mold.pieces import ContactWalls, Solid, cavity_check, from_manifold, seals, signed_volume, to_manifold
from mold.removal import blocked_by, frame, removal_table

#: A flange's pin reaches this share of a lug's thickness into each lug.
PIN_DEPTH = 0.75
#: A lug starts this share of the contact wall's width inside its rim, so that
#: it overlaps its piece instead of touching it.
LUG_OVERLAP = 0.4
#: Rounds of taking back the flanges of pieces that stopped coming out.
MAX_ROUNDS = 3
#: Flange candidates tried per seam, as a multiple of the flanges wanted.
TRIES = 3


@dataclass(frozen=True)
class FlangeOptions:
    """Flange sizes, input units.

    Attributes
    ----------
    thickness : float
        Each lug's thickness across the wall's plane.
    width : float
        How far a lug reaches out from the wall's rim.
    length : float
        A lug's length along the seam (it holds the bolt and the pin side by side).
    bolt_diameter : float
        Diameter of the bolt hole through both lugs.
    spacing : float
        Seam length per flange wanted (at least two per seam that has room).
    """

    thickness: float
    width: float
    length: float
    bolt_diameter: float
    spacing: float


@dataclass(frozen=True)
class Flange:
    """A pair of lugs between two pieces.

    Attributes
    ----------
    pieces : (int, int)
        (f, g): f comes out first.
    center : (3,) float64
        Where the lugs meet the wall's rim, mid-length.
    normal : (3,) float64
        Unit normal of the lugs' common plane, from f into g.
    bolt : (3,) float64 or None
        Centre of the bolt hole (axis ``normal``), or None where a piece
        leaves no room for a bolt's head.
    key : Key or None
        None where f slides nearly along the wall (no pin could come out).
    """

    pieces: tuple[int, int]
    center: np.ndarray
    normal: np.ndarray
    bolt: np.ndarray | None
    key: Key | None


@dataclass
class Flanged:
    """Pieces with their flanges.

    Attributes
    ----------
    solids : list of Solid
    flanges : list of Flange
    keys : list of Key
        Every key: on the flanges and on the other contacts.
    walls : list of dict
        Per pair of neighbouring pieces: ``pieces``, ``seam_length``,
        ``flanges``, ``keys``, ``bolts`` and ``reason`` (why fewer than two
        flanges, or None).
    taken_back : list of dict
        Flanges and keys removed because a piece stopped coming out or because
        they opened the cavity: ``pieces``, ``flange``, ``center``, ``reason``.
    """

    solids: list[Solid]
    flanges: list[Flange] = field(default_factory=list)
    keys: list[Key] = field(default_factory=list)
    walls: list[dict] = field(default_factory=list)
    taken_back: list[dict] = field(default_factory=list)


@dataclass(frozen=True)
class _Seam:
    """The seam edges between two pieces: ends p, q (k,) int64, the face on a's side fa (k,)."""

    a: int
    b: int
    p: np.ndarray
    q: np.ndarray
    fa: np.ndarray


def seams(F: np.ndarray, segment_of_face: np.ndarray) -> list[_Seam]:
    """The seam edges of every pair of neighbouring segments (a < b)."""
    n = int(F.max()) + 1
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    hf = np.tile(np.arange(len(F)), 3)
    key = he.min(1) * n + he.max(1)
    o = np.argsort(key, kind="stable")
    same = np.flatnonzero(key[o][1:] == key[o][:-1])
    i, j = o[same], o[same + 1]
    sa, sb = segment_of_face[hf[i]], segment_of_face[hf[j]]
    cut = sa != sb
    i, j, sa, sb = i[cut], j[cut], sa[cut], sb[cut]
    lo, hi = np.minimum(sa, sb), np.maximum(sa, sb)
    fa = np.where(sa < sb, hf[i], hf[j])
    out = []
    for a, b in np.unique(np.stack([lo, hi], 1), axis=0).reshape(-1, 2):
        k = (lo == a) & (hi == b)
        out.append(_Seam(int(a), int(b), he[i[k], 0], he[i[k], 1], fa[k]))
    return out


@dataclass(frozen=True)
class _Frame:
    """A flange's frame: origin on the rim, seam tangent e, outward u, normal m (a into b)."""

    origin: np.ndarray
    e: np.ndarray
    u: np.ndarray
    m: np.ndarray
    overlap: float

    def box(self, lo, hi):
        """The box [lo, hi] in (e, u, m) coordinates (manifold3d)."""
        import manifold3d as m3d

        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        M = np.zeros((3, 4))
        M[:, 0], M[:, 1], M[:, 2] = self.e, self.u, self.m
        M[:, 3] = self.origin + M[:, :3] @ lo
        return m3d.Manifold.cube(hi - lo).transform(M)

    def at(self, e: float, u: float, m: float = 0.0) -> np.ndarray:
        return self.origin + e * self.e + u * self.u + m * self.m


def _frame(V: np.ndarray, walls: ContactWalls, sm: _Seam, k: int, reach: float,
           face_centre: np.ndarray) -> _Frame | None:
    """The frame of a flange centred on seam edge k, from the seam edges within
    ``reach``: their mean tangent and wall direction; None without a wall there."""
    P, Q = V[sm.p], V[sm.q]
    mid = 0.5 * (P + Q)
    near = np.linalg.norm(mid - mid[k], axis=1) <= reach
    t = Q[near] - P[near]
    t *= np.sign(t @ (Q[k] - P[k]))[:, None]
    e = t.sum(0)
    ends = np.r_[sm.p[near], sm.q[near]]
    w = walls.V[walls.rim[ends]] - V[ends]
    ek = np.r_[sm.p[k], sm.q[k]]
    width = float(np.linalg.norm(walls.V[walls.rim[ek]] - V[ek], axis=1).min())
    if width <= 0.0 or np.linalg.norm(e) == 0.0:
        return None
    e /= np.linalg.norm(e)
    w = w.sum(0)
    m = np.cross(e, w)
    if np.linalg.norm(m) < 1e-9 * np.linalg.norm(w):
        return None
    m /= np.linalg.norm(m)
    if m @ (face_centre - mid[k]) > 0:  # m points from a's face into b
        m = -m
    u = np.cross(m, e)
    if u @ w < 0:
        u, e = -u, -e
    rim = 0.5 * (walls.V[walls.rim[sm.p[k]]] + walls.V[walls.rim[sm.q[k]]])
    return _Frame(rim, e, u, m, LUG_OVERLAP * width)


@dataclass
class _Parts:
    """What one flange or key adds to and takes from its two pieces (manifold3d)."""

    pieces: tuple[int, int]
    flange: Flange | None
    lugs: tuple | None  # (on a, on b)
    hole: object | None
    key: Key | None
    ident: tuple = ()


@dataclass(frozen=True)
class _Scene:
    """Everything a flange must keep clear of, and the sizes (manifold3d; input units)."""

    cut: list
    cast: object
    clear: list
    directions: np.ndarray
    options: FlangeOptions | None
    keys: KeyOptions | None
    tol: float
    rank: list
    scale: float
    cast_solid: Solid
    solids: dict = field(default_factory=dict)

    def solid(self, q: int) -> Solid:
        """Piece q as it is now (arrays, cached per version)."""
        got = self.solids.get(q)
        if got is None or got[0] is not self.cut[q]:
            got = (self.cut[q], from_manifold(self.cut[q]))
            self.solids[q] = got
        return got[1]


def _may_meet(A: Solid, B: Solid, d: np.ndarray) -> bool:
    """Whether A pulled along d can reach B at all (their boxes' shadows overlap
    across d and B reaches past A's back along d)."""
    R = frame(d)
    a, b = A.V @ R.T, B.V @ R.T
    return bool((a[:, :2].min(0) <= b[:, :2].max(0)).all() and (b[:, :2].min(0) <= a[:, :2].max(0)).all()
                and b[:, 2].max() >= a[:, 2].min())


def _free(sc: _Scene, part, p: int, own: list[int]) -> bool:
    """Whether ``part`` (manifold3d), fixed to piece p, keeps the removal order:
    every piece leaving before p misses it, and pulled along d_p it misses
    every piece leaving after p and the cast (:func:`mold.removal.blocked_by`)."""
    P = from_manifold(part)
    for q in own:
        if q == p:
            continue
        Q = sc.solid(q)
        mover, still, d = (Q, P, sc.directions[q]) if sc.rank[q] < sc.rank[p] else (P, Q, sc.directions[p])
        if _may_meet(mover, still, d) and blocked_by(mover.V, mover.F, still.V, still.F, d, sc.scale).blocked:
            return False
    C = sc.cast_solid
    return not (_may_meet(P, C, sc.directions[p])
                and blocked_by(P.V, P.F, C.V, C.F, sc.directions[p], sc.scale).blocked)


def _bolt(sc: _Scene, fr: _Frame, near: list, reach: float):
    """The bolt hole through both lugs (reaching ``reach`` out), near their
    outer edge, or None when a piece (``near``) or the cast leaves no room for
    the bolt's head and nut."""
    o, T = sc.options, sc.options.thickness
    c, r = fr.at(-o.length / 4, max(reach / 2, reach - 1.5 * o.bolt_diameter)), o.bolt_diameter / 2
    head = max(T, o.bolt_diameter)
    room = cylinder(c + T * fr.m, fr.m, head, 2 * r) + cylinder(c - (T + head) * fr.m, fr.m, head, 2 * r)
    if meets(room, [*near, sc.cast], sc.tol) is not None:
        return None, c
    return cylinder(c - 1.5 * T * fr.m, fr.m, 3.0 * T, r), c


def _flange(sc: _Scene, fr: _Frame, a: int, b: int, f: int, own: list[int], placed: list) -> _Parts | str:
    """The flange between a and b in frame fr with a bolt, its lugs reaching
    out ``width`` or, where a piece covers the bolt's seat, twice that; else
    the first with a key; or why none."""
    assert sc.options is not None
    first = _candidate(sc, fr, a, b, f, own, placed, sc.options.width)
    if isinstance(first, _Parts) and first.hole is not None:
        return first
    longer = _candidate(sc, fr, a, b, f, own, placed, 2.0 * sc.options.width)
    if isinstance(longer, _Parts) and (longer.hole is not None or isinstance(first, str)):
        return longer
    return first


def _candidate(sc: _Scene, fr: _Frame, a: int, b: int, f: int, own: list[int], placed: list,
               reach: float) -> _Parts | str:
    """One flange between a and b in frame fr, its lugs reaching ``reach`` out, or why not."""
    o, T = sc.options, sc.options.thickness
    lug_a = fr.box([-o.length / 2, -fr.overlap, -T], [o.length / 2, reach, 0.0])
    lug_b = fr.box([-o.length / 2, -fr.overlap, 0.0], [o.length / 2, reach, T])
    others = [sc.cut[h] for h in own if h not in (a, b)]
    if meets(lug_a + lug_b, others + placed + sc.clear, sc.tol) is not None:
        return "another piece, flange or channel is in the way"
    # where a lug reaches the cast it lies over its own piece's patch (inside
    # that piece) or over the other's (inside the other, trimmed away)
    lug_a, lug_b = lug_a - sc.cut[b] - sc.cast, lug_b - sc.cut[a] - sc.cast
    for lug, s in ((lug_a, a), (lug_b, b)):  # it must run into its piece along its inner edge
        if len(lug.decompose()) != 1 or (lug ^ sc.cut[s]).volume() < 0.25 * fr.overlap * o.length * T:
            return "a lug would not hold on to its piece"
    g = b if f == a else a
    m_fg = fr.m if f == a else -fr.m
    if sc.directions[f] @ m_fg > 1e-3:
        return "the wall's plane does not let the pieces slide apart here"
    if not (_free(sc, lug_a, a, own) and _free(sc, lug_b, b, own)):
        return "a lug would be in the way of a piece coming out, or it would be blocked"
    hole, centre = _bolt(sc, fr, [sc.cut[h] for h in own] + placed, reach)
    lug_f, lug_g = (lug_a, lug_b) if f == a else (lug_b, lug_a)
    key = None if sc.keys is None else key_at(fr.at(o.length / 4, reach / 2), m_fg, sc.directions[f], f, g,
                                              (lug_f + sc.cut[f], lug_g + sc.cut[g]), sc.cast, sc.keys, sc.tol,
                                              depth=PIN_DEPTH * T)
    if key is not None and hole is not None and meets(key_solids(key)[1], [hole], sc.tol) is not None:
        key = None
    if key is not None and not _free(sc, key_solids(key)[0], g, own):
        key = None
    if hole is None and key is None:
        return "no room for a bolt or a key"
    fl = Flange((f, g), fr.origin.copy(), m_fg.copy(), None if hole is None else centre, key)
    return _Parts((a, b), fl, (lug_a, lug_b), hole, key)


def _apply(cut: list, parts: _Parts) -> None:
    """Add the lugs and the pin, cut the bolt hole and the socket (in place)."""
    a, b = parts.pieces
    if parts.lugs is not None:
        cut[a] = cut[a] + parts.lugs[0]
        cut[b] = cut[b] + parts.lugs[1]
    if parts.hole is not None:
        cut[a], cut[b] = cut[a] - parts.hole, cut[b] - parts.hole
    if parts.key is not None:
        pin, socket = key_solids(parts.key)
        cut[parts.key.socket_piece] = cut[parts.key.socket_piece] - socket
        cut[parts.key.pin_piece] = cut[parts.key.pin_piece] + pin


def _contact_keys(sc: _Scene, f: int, g: int, want: int, skip: set, tag: tuple, own: list[int]) -> list[_Parts]:
    """Up to ``want`` keys where f touches g, spread over the contact."""
    if sc.keys is None:
        return []
    d = sc.directions[f]
    diag = float(np.linalg.norm(np.subtract(*np.reshape(sc.cut[f].bounding_box(), (2, 3)))))
    C, N = contact(from_manifold(sc.cut[f]), sc.cut[g], 1e-6 * diag)
    ok = -(N @ d) >= np.sin(np.radians(KEY_MIN_ANGLE_DEG))
    C, N = C[ok], N[ok]
    out: list[_Parts] = []
    for k in spread(C, TRIES * want, 4.0 * sc.keys.diameter):
        if len(out) == want:
            break
        if (*tag, k) in skip:
            continue
        key = key_at(C[k], N[k], d, f, g, (sc.cut[f], sc.cut[g]), sc.cast, sc.keys, sc.tol)
        pin, socket = key_solids(key) if key is not None else (None, None)
        if key is not None and meets(socket, sc.clear, sc.tol) is None and _free(sc, pin, g, own):
            part = _Parts(tag[:2], None, None, None, key, (*tag, k))
            _apply(sc.cut, part)
            out.append(part)
    return out


def _pair(sc: _Scene, V: np.ndarray, sm: _Seam, walls: ContactWalls, own: list[int], f: int, placed: list,
          skip: set, centre: np.ndarray) -> tuple[list[_Parts], dict]:
    """Flanges along one seam (in place on ``sc.cut``), and why candidates failed."""
    o = sc.options
    mid = 0.5 * (V[sm.p] + V[sm.q])
    length = float(np.linalg.norm(V[sm.q] - V[sm.p], axis=1).sum())
    if o is None:
        return [], {"seam_length": length, "rejected": {}}
    want = max(2, int(round(length / o.spacing)))
    why: dict[str, int] = {}
    got: list[_Parts] = []
    # away from the seam's ends: there it meets a third piece
    deg = np.bincount(np.r_[sm.p, sm.q])
    ends = np.flatnonzero((deg != 2) & (deg > 0))
    away = (np.linalg.norm(mid[:, None] - V[ends][None], axis=2).min(1) if len(ends)
            else np.full(len(mid), np.inf))
    fine = np.flatnonzero(away >= 0.5 * o.length)
    for i in spread(mid[fine], TRIES * want, o.length, first=int(np.argmax(away[fine])) if len(fine) else None):
        k = int(fine[i])
        if len(got) == want:
            break
        if (sm.a, sm.b, "flange", k) in skip:
            continue
        fr = _frame(V, walls, sm, k, o.length / 2, centre[sm.fa[k]])
        res = "there is no contact wall here" if fr is None else _flange(sc, fr, sm.a, sm.b, f, own, placed)
        if isinstance(res, str):
            why[res] = why.get(res, 0) + 1
            continue
        res.ident = (sm.a, sm.b, "flange", k)
        _apply(sc.cut, res)
        placed += list(res.lugs or ())
        got.append(res)
    return got, {"seam_length": length, "rejected": why}


def _place(man: list, V: np.ndarray, F: np.ndarray, pairs: list[_Seam], walls: ContactWalls, groups: MoldGroups,
           casts: list, order: list[int | None], sc_base: dict, skip: set,
           progress: Callable[[float, str], None]) -> tuple[list, list[_Parts], list[dict]]:
    """Flanges on every seam and keys on every contact, pair by pair (skipping
    the candidates ``skip``; ``casts``: per mold, (manifold3d, Solid)): the
    changed pieces (manifold3d), the parts, and a row per pair."""
    cut, parts, rows = list(man), [], []
    cache: dict = {}
    placed: list = []
    centre = V[F].mean(1)
    rank = [np.inf if r is None else r for r in order]
    for i, sm in enumerate(pairs):
        progress(i / len(pairs), f"pieces {sm.a} and {sm.b} ({i + 1}/{len(pairs)})")
        g_ = int(groups.segment[sm.a])
        sc = _Scene(cut, casts[g_][0], rank=rank, cast_solid=casts[g_][1], solids=cache, **sc_base)
        own = [int(s) for s in groups.pieces_of(g_)]
        f = sm.a if rank[sm.a] <= rank[sm.b] else sm.b
        g = sm.b if f == sm.a else sm.a
        got, row = _pair(sc, V, sm, walls, own, f, placed, skip, centre)
        have = sum(p.key is not None for p in got)
        if have < 2:
            got += _contact_keys(sc, f, g, 2 - have, skip, (sm.a, sm.b, "key"), own)
        parts += got
        flanges = [p for p in got if p.flange is not None]
        keys = sum(p.key is not None for p in got)
        reason = None
        if len(flanges) < 2 or keys < 2:
            why = row["rejected"]
            reason = max(why, key=lambda r: why[r]) if why else "the seam is too short"
        rows.append({"pieces": [sm.a, sm.b], **row, "flanges": len(flanges), "keys": keys,
                     "bolts": sum(p.hole is not None for p in flanges), "reason": reason})
    return cut, parts, rows


def _sealed(pieces: list, cast: Solid, bodies: int) -> bool:
    """Whether the pieces (manifold3d) enclose their cast's cavity (:func:`mold.pieces.cavity_check`)."""
    return seals(cavity_check(pieces, signed_volume(cast.V, cast.F), bodies))


def _leaking(man: list, cut: list, parts: list[_Parts], casts: list, groups: MoldGroups,
             sealed: list[bool], plugs: list[list] | None = None) -> set:
    """The parts that open a cavity the bare pieces ``man`` sealed (with each
    mold's ``plugs``, manifold3d, in the channels cut into it): in every mold
    whose flanged pieces ``cut`` leak, its parts are applied again one by one
    and each one after which the mold leaks is left out (its ``ident``)."""
    out: set = set()
    for g in range(groups.count):
        own = [int(s) for s in groups.pieces_of(g)]
        fill = [] if plugs is None else plugs[g]
        if not sealed[g] or _sealed([cut[s] for s in own] + fill, casts[g][1], int(groups.bodies[g])):
            continue
        trial = list(man)
        for p in parts:
            if not set(p.pieces) <= set(own):
                continue
            before = list(trial)
            _apply(trial, p)
            if not _sealed([trial[s] for s in own] + fill, casts[g][1], int(groups.bodies[g])):
                out.add(p.ident)
                trial = before
    return out


def add_flanges(pieces: list[Solid], V: np.ndarray, F: np.ndarray, segment_of_face: np.ndarray,
                directions: np.ndarray, walls: ContactWalls, groups: MoldGroups, order: list[int | None],
                options: FlangeOptions | None, keys: KeyOptions | None,
                keep_clear: list[Solid] | None = None,
                progress: Callable[[float, str], None] | None = None,
                plugs: list[tuple[int, Solid]] | None = None) -> Flanged:
    """Flanges with bolt holes, and keys, between every two neighbouring pieces.

    Parameters
    ----------
    pieces : list of Solid
        The mold pieces (closed, outward), input units.
    V : (n, 3) float64
        The cast's vertices (the cavity the pieces were built around).
    F : (m, 3) int64
        Its faces, closed.
    segment_of_face : (m,) int64
    directions : (S, 3) float64
        Unit pull direction of each piece.
    walls : ContactWalls
        The contact walls the pieces were built with.
    groups : MoldGroups
    order : list of int or None
        Per piece, its place in the removal order (None: it does not come out).
    options : FlangeOptions or None
        None: keys only.
    keys : KeyOptions or None
        None: no keys.
    keep_clear : list of Solid, optional
        Solids no lug or socket may meet (the channels).
    progress : callable (fraction, message), optional
    plugs : list of (int, Solid), optional
        (mold, solid) pairs that fill the channels cut into that mold's
        pieces (:attr:`mold.channels.CutChannels.plugs`): the cavity is
        checked with them.

    Returns
    -------
    Flanged
        Every piece that came out before still comes out, and every mold whose
        pieces sealed its cavity still seals it (else the flanges and keys on
        such a piece, or the ones that opened the cavity, are taken back; after
        :data:`MAX_ROUNDS` rounds, all).
    """
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    man = [to_manifold(p, precise=True) for p in pieces]
    casts = [(to_manifold(c, precise=True), c) for c in mold_casts(V, F, groups)]
    sc_base = {"clear": [to_manifold(c, precise=True) for c in keep_clear or []], "directions": directions,
               "options": options, "keys": keys, "tol": 1e-9 * diag**3, "scale": diag}
    pairs = seams(F, segment_of_face)
    came_out = {s for s, r in enumerate(order) if r is not None}
    fill = [[to_manifold(p, precise=True) for k, p in plugs or [] if k == g and len(p.F)] for g in range(groups.count)]
    sealed = [_sealed([man[s] for s in groups.pieces_of(g)] + fill[g], casts[g][1], int(groups.bodies[g]))
              for g in range(groups.count)]
    skip: set = set()
    taken: list[dict] = []
    for r in range(MAX_ROUNDS):
        def step(f: float, msg: str, r: int = r) -> None:
            if progress is not None:
                progress(f if r == 0 else 0.9 + 0.1 * f, msg if r == 0 else f"again: {msg}")
        cut, parts, rows = _place(man, V, F, pairs, walls, groups, casts, order, sc_base, skip, step)
        solids = [from_manifold(c) if c is not p else s for c, p, s in zip(cut, man, pieces, strict=True)]
        tab = removal_table(solids, directions, V, F, True, diag, molds=(groups.segment, groups.face))
        split = {s for s, c in enumerate(cut) if c is not man[s] and len(c.decompose()) > 1}
        lost = (came_out - set(tab.order)) | split
        leaks = _leaking(man, cut, parts, casts, groups, sealed, fill) if not lost else set()
        if not lost and not leaks:
            return Flanged(solids, [p.flange for p in parts if p.flange is not None],
                           [p.key for p in parts if p.key is not None], rows, taken)
        for p in parts:
            if set(p.pieces) & lost or p.ident in leaks:
                skip.add(p.ident)
                taken.append({"pieces": list(p.pieces), "flange": p.flange is not None,
                              "center": (p.flange.center if p.flange is not None else p.key.start).tolist(),
                              "reason": "it opened the cavity" if p.ident in leaks else "a piece stopped coming out"})
    rows = [dict(r, flanges=0, keys=0, bolts=0, reason="flanges and keys kept a piece from coming out") for r in rows]
    return Flanged(list(pieces), [], [], rows, taken)
