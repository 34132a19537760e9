"""Carving pieces along a removal order (mold.sequence)."""

import numpy as np
import trimesh

from mold.pieces import Solid, signed_volume, sweep_solid, to_manifold
from mold.removal import blocked_by
from mold.sequence import carve_sequence, carving_order

FAR = 50.0


def _box(lo, hi):
    b = trimesh.creation.box(bounds=[lo, hi])
    return Solid(np.asarray(b.vertices), np.asarray(b.faces, dtype=np.int64))


def _path(patch: Solid, d) -> Solid:
    return sweep_solid(patch.V, patch.F, np.asarray(d, float), FAR, "plane")


def _blocked_table(solids, D, diag):
    k = len(solids)
    out = np.zeros((k, k), dtype=bool)
    for a in range(k):
        for b in range(k):
            if a != b:
                out[a, b] = blocked_by(solids[a].V, solids[a].F, solids[b].V, solids[b].F, D[a], diag).blocked
    return out


def test_order_follows_the_blocking_and_breaks_a_cycle_at_the_cheapest_piece():
    blocked = np.zeros((4, 4), dtype=bool)
    blocked[0, 1] = True  # 1 is in 0's way: 1 leaves first
    blocked[2, 3] = blocked[3, 2] = True  # a cycle: 3's path costs less
    cost = np.zeros((4, 4))
    cost[2, 3], cost[3, 2] = 0.5, 0.1
    order = carving_order(blocked, np.array([False, False, False, False]), lambda a, b: cost[a, b])
    assert order.index(1) < order.index(0)
    assert order.index(3) < order.index(2)
    by_cast = np.array([False, True, False, False])
    assert carving_order(blocked, by_cast, lambda a, b: cost[a, b])[-1] == 1  # blocked by the cast: last


def _quad(*corners) -> Solid:
    return Solid(np.array(corners, dtype=np.float64), np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64))


def _corner(b_patch_top: float = 1.0):
    """The cast is the unit cube. A, pulled +z, sits on its top and overhangs to
    x = -1; B, pulled -x, sits on its left face and rises to z = 1.5: they
    share [-1, 0] x [0, 1] x [1, 1.5] and each is in the other's way."""
    a, b = _box([-1, 0, 1], [1, 1, 2]), _box([-2, 0, 0], [0, 1, 1.5])
    D = np.array([[0, 0, 1.0], [-1.0, 0, 0]])
    patches = [_quad([0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]),
               _quad([0, 0, 0], [0, 1, 0], [0, 1, b_patch_top], [0, 0, b_patch_top])]
    paths = [_path(_quad([-1, 0, 1], [1, 0, 1], [1, 1, 1], [-1, 1, 1]), D[0]),
             _path(_quad([0, 0, 0], [0, 1, 0], [0, 1, 1.5], [0, 0, 1.5]), D[1])]
    return [a, b], D, patches, paths


def test_two_overlapping_pieces_are_carved_apart_and_come_off_in_order():
    """A's path costs B less of its volume than B's costs A: A leaves first and B
    gives up the shared block; then nothing overlaps, the union is the same,
    B keeps its cavity face and each piece leaves in the order."""
    solids, D, patches, paths = _corner()
    assert (to_manifold(solids[0]) ^ to_manifold(solids[1])).volume() > 0.49
    blocked = np.array([[False, True], [True, False]])  # overlapping pieces count as blocking each other
    union = (to_manifold(solids[0]) + to_manifold(solids[1])).volume()
    seq = carve_sequence(solids, paths, patches, blocked, np.array([False, False]), diag=4.0)
    assert seq.order == [0, 1]
    assert [(c["piece"], c["by"]) for c in seq.carved] == [(1, 0)] and seq.refused == []
    assert abs(seq.carved[0]["volume"] - 0.5) < 1e-9
    x, y = seq.solids
    assert x is solids[0]
    assert (to_manifold(x) ^ to_manifold(y)).volume() < 1e-9
    assert abs((to_manifold(x) + to_manifold(y)).volume() - union) < 1e-6
    assert abs(signed_volume(y.V, y.F) - 2.5) < 1e-9
    assert not _blocked_table(seq.solids, D, 4.0).any()


def test_a_carve_through_a_cavity_face_is_refused():
    """B's cavity face now rises into A's path: carving B would cut it."""
    solids, D, patches, paths = _corner(b_patch_top=1.5)
    seq = carve_sequence(solids, paths, patches, np.array([[False, True], [True, False]]),
                         np.array([False, False]), diag=4.0)
    assert seq.carved == [] and seq.solids[1] is solids[1]
    assert [r["reason"] for r in seq.refused] == ["the carve would cut the cavity or a wall"]


def test_a_carve_the_caller_refuses_is_undone():
    solids, D, patches, paths = _corner()
    seq = carve_sequence(solids, paths, patches, np.array([[False, True], [True, False]]),
                         np.array([False, False]), diag=4.0, accept=lambda s: False)
    assert seq.carved == [] and seq.solids[1] is solids[1]
    assert [r["reason"] for r in seq.refused] == ["the carve would open the cavity"]
