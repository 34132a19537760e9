"""Sprue and air vents cut through the mold pieces (not in Herholz et al. 2015).

With the pour orientation of :mod:`mold.pour`, every body gets a sprue: a
channel from its highest point out of the mold, widening into a funnel where
it leaves the last piece; every other persistent local maximum gets a thin
vent. A channel runs straight up when nothing of the cast is above its
start, else along the shortest clear direction tilted at most
:data:`MAX_TILT_DEG` from up (air still rises along it). Channels are
subtracted from the pieces they cross with manifold3d booleans.

Cutting only removes material, so a piece that came out before still comes
out (a subset of a free solid is free) and no two pieces start to overlap;
what can break is a piece split in two by a channel, which is reported. The
cavity check of :mod:`mold.certify` runs on the cut pieces with every channel
plugged (:attr:`CutChannels.plugs`): the channel minus the cast.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from mold.molds import MoldGroups, mold_casts
from mold.pieces import Solid, from_manifold, to_manifold
from mold.pour import PourChoice

ChannelKind = Literal["sprue", "vent"]

#: Largest tilt of a channel from the up direction, degrees.
MAX_TILT_DEG = 45.0
#: Tilts and azimuths tried when the way straight up is blocked.
TILTS_DEG, AZIMUTHS = (15.0, 30.0, 45.0), 8
#: Segments of a channel's circle.
CIRCLE_SEGMENTS = 24
#: The funnel's cut goes on past the mold's outside by this share of its radius.
FUNNEL_LID = 0.05
#: A plug is this much wider than its channel, so that it overlaps the cut
#: walls instead of meeting them to rounding.
PLUG_FATTEN = 1.05


@dataclass(frozen=True)
class ChannelOptions:
    """Channel sizes, input units.

    Attributes
    ----------
    sprue_diameter : float
    funnel_diameter : float
        The funnel's top; it is as high as it is wide, and cut only where the
        sprue runs through at least twice that height of mold.
    vent_diameter : float
    """

    sprue_diameter: float
    funnel_diameter: float
    vent_diameter: float


@dataclass(frozen=True)
class Channel:
    """One channel.

    Attributes
    ----------
    kind : {"sprue", "vent"}
    mold : int
        The mold (:mod:`mold.molds`) it belongs to.
    start : (3,) float64
        The cast's vertex it starts from.
    axis : (3,) float64
        Unit direction it runs along (up or tilted).
    length : float
        From ``start`` to where it leaves the mold, input units.
    radius : float
    pieces : tuple of int
        Pieces it was cut through.
    solid : Solid
        The cutting solid (cylinder, plus the funnel for a sprue).
    """

    kind: ChannelKind
    mold: int
    start: np.ndarray
    axis: np.ndarray
    length: float
    radius: float
    pieces: tuple[int, ...]
    solid: Solid


@dataclass
class CutChannels:
    """Pieces with their channels cut.

    Attributes
    ----------
    solids : list of Solid
        The cut pieces, in piece order.
    channels : list of Channel
    plugs : list of Solid
        Each channel, a little wider (:data:`PLUG_FATTEN`), minus the cast:
        with them the pieces seal the cavity again.
    split : list of int
        Pieces a channel cut into several parts.
    blocked : list of dict
        Maxima that got no vent: ``{"vertex", "point"}`` (no clear way up).
    """

    solids: list[Solid]
    channels: list[Channel] = field(default_factory=list)
    plugs: list[Solid] = field(default_factory=list)
    split: list[int] = field(default_factory=list)
    blocked: list[dict] = field(default_factory=list)


def _rotation_to(w: np.ndarray) -> np.ndarray:
    """(3, 3) rotation taking +z to the unit vector w."""
    z = np.array([0.0, 0.0, 1.0])
    v, c = np.cross(z, w), float(z @ w)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def channel_solid(start: np.ndarray, axis: np.ndarray, length: float, radius: float, depth: float,
                  funnel: tuple[float, float] | None = None):
    """A cylinder from ``depth`` below ``start`` to a radius past ``length`` along
    ``axis`` (manifold3d), with a frustum ``funnel = (top radius, height)`` ending
    at ``length`` and a thin lid of the top radius above it."""
    import manifold3d as m3d

    top = length + radius
    shape = m3d.Manifold.cylinder(top + depth, radius, radius, CIRCLE_SEGMENTS).translate([0.0, 0.0, -depth])
    if funnel is not None:
        R, h = funnel
        cone = m3d.Manifold.cylinder(h, radius, R, CIRCLE_SEGMENTS).translate([0.0, 0.0, length - h])
        lid = m3d.Manifold.cylinder(FUNNEL_LID * R, R, R, CIRCLE_SEGMENTS).translate([0.0, 0.0, length - 1e-3 * h])
        shape = shape + cone + lid
    M = np.zeros((3, 4))
    M[:, :3] = _rotation_to(axis)
    M[:, 3] = start
    return shape.transform(M)


def _directions(up: np.ndarray) -> np.ndarray:
    """Up first, then tilts around it (increasing tilt)."""
    R = _rotation_to(up)
    out = [up]
    for t in np.radians(TILTS_DEG):
        for a in np.arange(AZIMUTHS) * 2 * np.pi / AZIMUTHS:
            out.append(R @ np.array([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), np.cos(t)]))
    return np.array(out)


def _exit_length(pieces: list, boxes: np.ndarray, origins: list[np.ndarray], w: np.ndarray, reach: float) -> float:
    """How far along w from the origins (the channel's axis and rim) the last of
    the pieces (manifold3d, bounding boxes (k, 6)) ends: where a channel leaves
    the mold all round."""
    out = 0.0
    for a in origins:
        b = a + w * reach
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        for m, box in zip(pieces, boxes, strict=True):
            if (box[:3] > hi).any() or (box[3:] < lo).any():
                continue
            out = max([out, *(h.distance * reach for h in m.ray_cast(a, b))])
    return out


def _routes(cast, pieces: list, boxes: np.ndarray, p: np.ndarray, up: np.ndarray, reach: float, radius: float,
            straight: bool) -> list[tuple[np.ndarray, float]]:
    """The clear ways out of the mold from cast point p, best first: (axis,
    length) for every direction tried (up, then tilts) whose axis and eight rim
    lines at ``radius`` miss the cast, with the length where the last of those
    lines leaves the mold; straight up first when it is clear and
    ``straight``, the rest by length."""
    clear = []
    for k, w in enumerate(_directions(up)):
        a = p + w * (1e-6 * reach)
        side = np.cross(w, [1.0, 0.0, 0.0] if abs(w[0]) < 0.9 else [0.0, 1.0, 0.0])
        side /= np.linalg.norm(side)
        rim = [a + radius * (np.cos(t) * side + np.sin(t) * np.cross(w, side)) for t in np.arange(8) * np.pi / 4]
        if any(cast.ray_cast(o + w * radius, o + w * reach) for o in [a, *rim]):
            continue  # the cast is above: the channel would run through it
        clear.append((not (straight and k == 0), _exit_length(pieces, boxes, [a, *rim], w, reach), k, w))
    return [(w, length) for _, length, _, w in sorted(clear, key=lambda c: c[:3])]


@dataclass
class _Attempt:
    solid: object
    funnel: tuple[float, float] | None
    cut: list
    crossed: list[int]
    splits: bool


def _attempt(cut: list, own: list[int], p: np.ndarray, w: np.ndarray, length: float, r: float,
             kind: ChannelKind, options: ChannelOptions, tol: float) -> _Attempt:
    """Cut one channel along w into copies of the pieces; a funnel where the sprue
    runs through enough of the mold to hold it."""
    funnel = ((options.funnel_diameter / 2, options.funnel_diameter)
              if kind == "sprue" and length >= 2 * options.funnel_diameter else None)
    solid = channel_solid(p, w, length, r, depth=2.0 * r, funnel=funnel)
    trial = list(cut)
    crossed = _cut(trial, own, solid, tol)
    return _Attempt(solid, funnel, trial, crossed, any(len(trial[s].decompose()) > 1 for s in crossed))


def _cut(cut: list, own: list[int], solid, tol: float) -> list[int]:
    """Subtract the channel solid from the pieces ``own`` it meets (in place); their ids."""
    box = np.asarray(solid.bounding_box())
    crossed = []
    for s in own:
        b = np.asarray(cut[s].bounding_box())
        if (b[:3] > box[3:]).any() or (b[3:] < box[:3]).any():
            continue
        after = cut[s] - solid
        if after.volume() < cut[s].volume() - tol:
            cut[s] = after
            crossed.append(s)
    return crossed


def cut_channels(pieces: list[Solid], cast_V: np.ndarray, cast_F: np.ndarray, groups: MoldGroups,
                 pour: PourChoice, options: ChannelOptions) -> CutChannels:
    """Sprue per body and a vent per persistent maximum, cut through the pieces.

    Parameters
    ----------
    pieces : list of Solid
        The mold pieces, input units.
    cast_V : (n, 3) float64
        The cast's vertices (the vertices the maxima index).
    cast_F : (m, 3) int64
    groups : MoldGroups
        Which mold each piece and cast face belongs to.
    pour : PourChoice
    options : ChannelOptions

    Returns
    -------
    CutChannels
    """
    man = [to_manifold(p, precise=True) for p in pieces]
    boxes = np.array([m.bounding_box() for m in man]).reshape(-1, 6)
    diag = float(np.linalg.norm(np.ptp(np.concatenate([cast_V, *[p.V for p in pieces]]), axis=0)))
    mold_of_vertex = np.full(len(cast_V), -1, dtype=np.int64)
    mold_of_vertex[cast_F.ravel()] = np.repeat(groups.face, 3)
    out = CutChannels(solids=list(pieces))
    todo: list[tuple[ChannelKind, int, float]] = [("sprue", int(v), options.sprue_diameter / 2)
                                                  for v in pour.maxima.tops]
    todo += [("vent", int(v), options.vent_diameter / 2) for v in pour.maxima.vents]
    cut, casts, by_mold = list(man), {}, mold_casts(cast_V, cast_F, groups)
    for kind, v, r in todo:
        g = int(mold_of_vertex[v])
        own = [int(s) for s in groups.pieces_of(g)]
        if g not in casts:
            casts[g] = to_manifold(by_mold[g], precise=True)
        p = cast_V[v]
        routes = _routes(casts[g], [man[s] for s in own], boxes[own], p, pour.up, 2.0 * diag, r, kind == "sprue")
        if not routes:
            out.blocked.append({"vertex": v, "point": p.tolist(), "kind": kind})
            continue
        first: tuple[_Attempt, np.ndarray, float] | None = None
        for w, length in routes:  # the best that splits no piece, else the best
            att = _attempt(cut, own, p, w, length, r, kind, options, 1e-12 * diag**3)
            first = first or (att, w, length)
            if not att.splits:
                break
        else:
            assert first is not None
            att, w, length = first
        cut, funnel = att.cut, att.funnel
        out.channels.append(Channel(kind, g, p.copy(), w, float(length), float(r), tuple(att.crossed),
                                    from_manifold(att.solid)))
        fat = None if funnel is None else (funnel[0] * PLUG_FATTEN, funnel[1])
        out.plugs.append(from_manifold(channel_solid(p, w, length, r * PLUG_FATTEN, 2.0 * r, fat) - casts[g]))
    for s in range(len(pieces)):
        if cut[s] is not man[s]:
            out.solids[s] = from_manifold(cut[s])
            if len(cut[s].decompose()) > 1:
                out.split.append(s)
    return out


def clearance(c: Channel, reach: float) -> Solid:
    """The channel and the space beyond its exit, ``reach`` further along its
    axis and as wide as the channel's widest part (its funnel): where the
    caster pours and the air leaves, kept free of anything added to the mold."""
    import manifold3d as m3d

    off = c.solid.V - c.start
    along = off @ c.axis
    wide = float(np.linalg.norm(off - along[:, None] * c.axis, axis=1).max())
    top = float(along.max())
    beyond = m3d.Manifold.cylinder(reach, wide, wide, CIRCLE_SEGMENTS)
    M = np.zeros((3, 4))
    M[:, :3] = _rotation_to(c.axis)
    M[:, 3] = c.start + (top - 0.5 * c.radius) * c.axis
    return from_manifold(to_manifold(c.solid, precise=True) + beyond.transform(M))
