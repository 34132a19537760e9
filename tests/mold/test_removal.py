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


def test_table_does_not_depend_on_threads_or_prepared_cast():
    """A column of three boxes pulled up, one beside it pulled sideways into
    the column, over a slab of cast: each box is held by those above, the
    side box by the column's middle box; the table is the same on one thread or three and
    with the cast's faces prepared beforehand."""
    from mold.removal import cast_faces, removal_table

    solids = [Solid(*_box([0, 0, z], [1, 1, z + 1])) for z in (0, 2, 4)] + [Solid(*_box([2, 0, 2], [3, 1, 3]))]
    D = np.array([UP, UP, UP, [-1.0, 0, 0]])
    cV, cF = _box([-1, -1, -2], [4, 2, -1])
    tabs = [removal_table(solids, D, cV, cF, True, 10.0, workers=w) for w in (1, 3)]
    tabs.append(removal_table(solids, D, cV, cF, True, 10.0, casts=cast_faces(cV, cF, True)))
    for t in tabs:
        np.testing.assert_array_equal(t.blocked, tabs[0].blocked)
        np.testing.assert_array_equal(t.by_cast, tabs[0].by_cast)
        assert t.order == tabs[0].order and t.contacts == tabs[0].contacts
    b = tabs[0].blocked
    assert b[0, 1] and b[0, 2] and b[1, 2] and not b[2].any() and b[3, 1] and b.sum() == 4
    assert tabs[0].order == [2, 1, 3, 0] and not tabs[0].by_cast.any()


def test_table_from_a_previous_one_equals_a_full_table():
    """The column of three boxes and the side box; the side box moved beside
    the top box (now held by it, no longer by the middle one), then the top box
    moved away: a table that tests only the pairs with a changed piece, from
    the previous table, equals a full table each time, contacts included."""
    from mold.removal import removal_table

    D = np.array([UP, UP, UP, [-1.0, 0, 0]])
    cV, cF = _box([-1, -1, -2], [4, 2, -1])
    solids = [Solid(*_box([0, 0, z], [1, 1, z + 1])) for z in (0, 2, 4)] + [Solid(*_box([2, 0, 2], [3, 1, 3]))]
    prev = removal_table(solids, D, cV, cF, True, 10.0)
    for i, box in ((3, ([2, 0, 4], [3, 1, 5])), (2, ([5, 5, 4], [6, 6, 5]))):
        solids = list(solids)
        solids[i] = Solid(*_box(*box))
        same = np.arange(4) != i
        full = removal_table(solids, D, cV, cF, True, 10.0)
        inc = removal_table(solids, D, cV, cF, True, 10.0, before=prev, same=same)
        np.testing.assert_array_equal(inc.blocked, full.blocked)
        np.testing.assert_array_equal(inc.by_cast, full.by_cast)
        assert inc.order == full.order and inc.contacts == full.contacts
        assert not np.array_equal(full.blocked, prev.blocked)  # the move changed who holds whom
        prev = inc
    assert full.blocked[0, 1] and not full.blocked[1].any() and not full.blocked[3].any()
