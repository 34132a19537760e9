"""Registration keys between touching mold pieces (not in Herholz et al. 2015).

Two pieces f and g touch where the contact walls of their seam meet
(Sec. 3.1) and where one was carved along the other's way out
(:mod:`mold.sequence`). At points of such a contact, a key is a pin on g in a
socket of f: a cylinder crossing the contact, half in each piece, and a
socket ``clearance`` wider and deeper. f, the piece removed first, moves along
d_f while g stays; the pin's axis is d_f, so the socket slides off it and the
removal order stands. A key needs d_f to cross the contact at
:data:`KEY_MIN_ANGLE_DEG` at least, the pin inside the two pieces, and the
socket clear of the cavity by :data:`CAVITY_MARGIN` key radii.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mold.channels import CIRCLE_SEGMENTS, _rotation_to
from mold.pieces import Solid
from segment.geometry import face_normals_areas

#: Smallest angle between the first piece's direction and the contact, degrees:
#: below it the pin would run along the contact.
KEY_MIN_ANGLE_DEG = 20.0
#: The pin runs this many key diameters into each piece, along its axis.
PIN_REACH = 1.5
#: The socket keeps at least this many key radii from the cavity.
CAVITY_MARGIN = 1.0


@dataclass(frozen=True)
class KeyOptions:
    """Key sizes, input units.

    Attributes
    ----------
    diameter : float
        The pin's.
    clearance : float
        Gap between pin and socket, all round and at the tip.
    """

    diameter: float
    clearance: float


@dataclass(frozen=True)
class Key:
    """A registration pin on piece ``pin_piece`` in a socket of ``socket_piece``.

    Attributes
    ----------
    start : (3,) float64
        Centre of the pin's root.
    axis : (3,) float64
        Unit axis from the root to the tip: the socket piece's direction.
    length : float
    radius : float
        The pin's; the socket's is ``radius + clearance``.
    clearance : float
    """

    pin_piece: int
    socket_piece: int
    start: np.ndarray
    axis: np.ndarray
    length: float
    radius: float
    clearance: float


def cylinder(start: np.ndarray, axis: np.ndarray, length: float, radius: float):
    """A cylinder from ``start`` along the unit ``axis`` (manifold3d); every
    cylinder along one axis gets the same polygon phase, so a pin and its
    socket are parallel prisms."""
    import manifold3d as m3d

    M = np.zeros((3, 4))
    M[:, :3] = _rotation_to(axis)
    M[:, 3] = start
    return m3d.Manifold.cylinder(length, radius, radius, CIRCLE_SEGMENTS).transform(M)


def meets(x, others: list, tol: float) -> int | None:
    """Index of the first of ``others`` (manifold3d) that x overlaps by more than tol."""
    box = np.asarray(x.bounding_box())
    for i, y in enumerate(others):
        b = np.asarray(y.bounding_box())
        if (b[:3] > box[3:]).any() or (b[3:] < box[:3]).any():
            continue
        if (x ^ y).volume() > tol:
            return i
    return None


def key_solids(key: Key):
    """(pin, socket) of a key (manifold3d)."""
    pin = cylinder(key.start, key.axis, key.length, key.radius)
    return pin, cylinder(key.start, key.axis, key.length + key.clearance, key.radius + key.clearance)


def contact(f: Solid, g, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Where solid f touches g (manifold3d): centroids (k, 3) and f's outward unit
    normals (k, 3) of f's faces whose centroid pushed ``eps`` outward lies in g."""
    N, A = face_normals_areas(f.V, f.F)
    C = f.V[f.F].mean(1)
    ok = A > 0
    C, N = C[ok], N[ok]
    w = np.asarray(g.winding_number(np.ascontiguousarray(C + eps * N)))
    inside = w > 0.5
    return C[inside], N[inside]


def key_at(x: np.ndarray, n: np.ndarray, d: np.ndarray, f: int, g: int, held: tuple, cast, options: KeyOptions,
           tol: float, depth: float | None = None) -> Key | None:
    """A key across the contact at x (f's outward normal n) along f's direction d,
    or None where d runs too close to the contact, the pin leaves the pieces
    ``held`` = (f, g) (manifold3d), or the socket comes near the cast. ``depth``:
    how deep the pin may reach into each piece across the contact (default no limit)."""
    s = float(-d @ n)
    if s < np.sin(np.radians(KEY_MIN_ANGLE_DEG)):
        return None
    r, reach = options.diameter / 2, PIN_REACH * options.diameter
    if depth is not None:
        reach = min(reach, depth / s)
    key = Key(g, f, x - reach * d, d.copy(), float(2 * reach), float(r), float(options.clearance))
    pin, _ = key_solids(key)
    if ((pin - held[0]) - held[1]).volume() > 1e-3 * pin.volume():
        return None
    margin = r * CAVITY_MARGIN
    guard = cylinder(key.start - margin * d, d, key.length + options.clearance + 2 * margin,
                     r + options.clearance + margin)
    if meets(guard, [cast], tol) is not None:
        return None
    return key


def spread(points: np.ndarray, count: int, gap: float, first: int | None = None) -> list[int]:
    """Up to ``count`` indices of points, each at least ``gap`` from the others,
    farthest first (from ``first``, default the point farthest from the mean)."""
    if len(points) == 0:
        return []
    chosen = [int(np.argmax(np.linalg.norm(points - points.mean(0), axis=1))) if first is None else first]
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    while len(chosen) < count:
        k = int(np.argmax(dist))
        if dist[k] < gap:
            break
        chosen.append(k)
        dist = np.minimum(dist, np.linalg.norm(points - points[k], axis=1))
    return chosen
