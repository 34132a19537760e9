"""Exact removability by translation (mold.removal), on boxes with known answers."""

import numpy as np
import pytest
import trimesh

from mold.pieces import Solid, removal_analysis
from mold.removal import blocked_by


def _box(lo, hi):
    b = trimesh.creation.box(bounds=[lo, hi])
    return np.asarray(b.vertices), np.asarray(b.faces, dtype=np.int64)


UNIT = _box([0, 0, 0], [1, 1, 1])
UP = np.array([0.0, 0.0, 1.0])
DIAG = 1.0


@pytest.mark.parametrize(
    ("other", "d", "blocked"),
    [
        (([0, 0, 2], [1, 1, 3]), UP, True),  # a box above, pulled up
        (([0, 0, -3], [1, 1, -2]), UP, False),  # a box below
        (([1, 0, 0], [2, 1, 1]), UP, False),  # sharing a wall parallel to d: slides
        (([1, 0, 0], [2, 1, 1]), np.array([1.0, 0, 1]) / np.sqrt(2), True),  # pulled into the neighbour
        (([1, 0, 0], [2, 1, 1]), np.array([-1.0, 0, 1]) / np.sqrt(2), False),  # pulled away from it
        (([0.2, 0.2, 1], [0.8, 0.8, 2]), UP, True),  # resting on top: touching faces lead into it
        (([2, 2, 2], [3, 3, 3]), UP, False),  # above, but beside in projection
    ],
)
def test_boxes(other, d, blocked):
    r = blocked_by(*UNIT, *_box(*other), d, DIAG)
    assert r.blocked is blocked
    if blocked:  # the contact lies on the moving box
        assert np.all(r.point >= -1e-9) and np.all(r.point <= 1 + 1e-9)


def test_thin_blocker_that_sampled_rays_miss():
    """A bar 0.02 wide crossing high above the box, its ends far outside: no
    face centroid of either solid lies over the other, so the sampled rays of
    removal_analysis see nothing, while the box plainly hits the bar."""
    bar = _box([-2.0, 0.49, 2.0], [3.0, 0.51, 2.01])
    assert blocked_by(*UNIT, *bar, UP, 5.0).blocked
    rays = removal_analysis([Solid(*UNIT), Solid(*bar)], np.array([UP, UP]), None, eps=1e-4)
    assert rays[0]["removable"]  # what the sampled test would have reported


def test_touching_at_an_edge_only_is_free():
    """B sits on the line x = 1 beyond the box's top edge, behind it elsewhere: no overlap of positive area."""
    wedge = _box([1.0, 0.0, 1.0], [2.0, 1.0, 2.0])
    assert not blocked_by(*UNIT, *wedge, UP, DIAG).blocked


def test_spheres_far_apart_and_stacked():
    s = trimesh.creation.icosphere(3)
    V, F = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    assert blocked_by(V, F, V + [0, 0, 3], F, UP, 5.0).blocked
    assert not blocked_by(V, F, V + [0, 0, -3], F, UP, 5.0).blocked
    assert not blocked_by(V, F, V + [3, 0, 0], F, UP, 5.0).blocked
