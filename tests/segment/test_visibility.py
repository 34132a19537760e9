"""Global accessibility: a face whose ray along its label's direction hits the
surface leaves that label's face set (segment.visibility)."""

import numpy as np
import trimesh
from helpers.facesets import make_facesets

from segment.visibility import blocked_memberships, drop_blocked


def _box_under_plate():
    """A unit box on z in [0, 1] and a thin plate over its left half at z in [2, 2.1]."""
    box = trimesh.creation.box(bounds=[[0, 0, 0], [1, 1, 1]]).subdivide().subdivide()
    plate = trimesh.creation.box(bounds=[[-0.2, -0.2, 2.0], [0.5, 1.2, 2.1]])
    m = trimesh.util.concatenate([box, plate])
    return np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64), len(box.faces)


def test_faces_under_a_plate_are_blocked_upward_only():
    V, F, nb = _box_under_plate()
    C = V[F].mean(1)
    N = trimesh.Trimesh(V, F, process=False).face_normals
    top = np.flatnonzero((np.arange(len(F)) < nb) & (N[:, 2] > 0.99))
    side = np.flatnonzero((np.arange(len(F)) < nb) & (N[:, 0] > 0.99))
    fs = make_facesets([[0, 0, 1.0], [1.0, 0, 0]], [top, side])
    b = blocked_memberships(V, F, fs, min_distance=0.01)
    under = C[fs.members, 0] < 0.5
    up = np.repeat([True, False], [len(top), len(side)])
    # exactly the top faces under the plate (x < 0.5) are blocked along +z
    np.testing.assert_array_equal(b, up & under)
    # a plate nearer than min_distance does not count
    assert not blocked_memberships(V, F, fs, min_distance=1.5).any()


def test_blocked_memberships_are_dropped_unless_a_face_has_no_other_label():
    V, F, nb = _box_under_plate()
    N = trimesh.Trimesh(V, F, process=False).face_normals
    top = np.flatnonzero((np.arange(len(F)) < nb) & (N[:, 2] > 0.99))
    tilted = top[: len(top) // 2]  # these are also members of a tilted direction's set
    fs = make_facesets([[0, 0, 1.0], [1.0, 0, 1.0]], [top, tilted])
    out, acc = drop_blocked(V, F, fs, min_distance=0.01)
    label = np.repeat([0, 1], [len(top), len(tilted)])
    blocked_up = set(fs.members[acc.blocked & (label == 0)].tolist())
    blocked_tilted = set(fs.members[acc.blocked & (label == 1)].tolist())
    free_elsewhere = set(tilted.tolist()) - blocked_tilted
    assert blocked_up and blocked_up & free_elsewhere and blocked_up - set(tilted.tolist())
    # +z keeps a blocked face only when the face has no unblocked label
    assert set(out.faces_of(0).tolist()) == set(top.tolist()) - (blocked_up & free_elsewhere)
    orphans = {f for f in blocked_up if f not in free_elsewhere}
    assert acc.kept_faces == len(orphans)
