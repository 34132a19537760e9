"""Carving overlapping pieces apart (mold.carve)."""

import numpy as np
import trimesh

from mold.carve import carve_overlaps
from mold.pieces import Solid, signed_volume, to_manifold
from mold.removal import blocked_by


def _box(lo, hi):
    b = trimesh.creation.box(bounds=[lo, hi])
    return Solid(np.asarray(b.vertices), np.asarray(b.faces, dtype=np.int64))


def test_two_overlapping_blocks_are_carved_apart_and_come_off():
    """A (x in [0, 2]) pulled to -x and B (x in [1.5, 3.5]) pulled to +x share a
    slab of 0.5: after the carve they touch, the union is the same and
    neither is in the other's way."""
    a, b = _box([0, 0, 0], [2, 1, 1]), _box([1.5, 0, 0], [3.5, 1, 1])
    D = np.array([[-1.0, 0, 0], [1.0, 0, 0]])
    shared = (to_manifold(a) ^ to_manifold(b)).volume()
    assert abs(shared - 0.5) < 1e-6
    c = carve_overlaps([a, b], D, [{"pieces": [0, 1], "volume": shared}], diag=4.0)
    assert len(c.carved) == 1
    x, y = c.solids
    assert (to_manifold(x) ^ to_manifold(y)).volume() < 1e-9
    union = to_manifold(x) + to_manifold(y)
    assert abs(union.volume() - 3.5) < 1e-5
    assert abs(signed_volume(x.V, x.F) + signed_volume(y.V, y.F) - 3.5) < 1e-5
    for p, q, d in ((x, y, D[0]), (y, x, D[1])):
        assert not blocked_by(p.V, p.F, q.V, q.F, d, 4.0).blocked


def test_a_carve_that_leaves_both_pieces_stuck_is_not_kept():
    """B sits inside a pocket of A's path whichever way is carved: pulled
    toward each other, no carve frees either, so nothing changes."""
    a, b = _box([0, 0, 0], [2, 1, 1]), _box([1.5, 0, 0], [3.5, 1, 1])
    D = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    shared = (to_manifold(a) ^ to_manifold(b)).volume()
    c = carve_overlaps([a, b], D, [{"pieces": [0, 1], "volume": shared}], diag=4.0)
    assert c.carved == [] and c.solids[0] is a and c.solids[1] is b


def test_a_rejected_carve_is_undone():
    a, b = _box([0, 0, 0], [2, 1, 1]), _box([1.5, 0, 0], [3.5, 1, 1])
    D = np.array([[-1.0, 0, 0], [1.0, 0, 0]])
    c = carve_overlaps([a, b], D, [{"pieces": [0, 1], "volume": 0.5}], diag=4.0, accept=lambda s: False)
    assert c.carved == [] and c.solids[0] is a
