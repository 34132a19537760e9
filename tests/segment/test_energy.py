import numpy as np
import pytest
from helpers.facesets import make_facesets
from shapely import Polygon
from shapely.affinity import translate

from segment.energy import EnergyOptions, SegmentationProblem, check_labeling
from segment.geometry import face_graph


def _strip():
    """Flat strip in the plane y = 0 over x in [-1, 1], z in [0, 1]; normals +y.
    Faces with centroid x < 0 form side i, x > 0 side j; the seam is x = 0."""
    xs = np.linspace(-1, 1, 5)
    zs = np.array([0.0, 1.0])
    V = np.array([[x, 0.0, z] for x in xs for z in zs])
    F = []
    for a in range(4):
        p, q, r, s = 2 * a, 2 * a + 2, 2 * a + 3, 2 * a + 1
        F += [[p, s, q], [q, s, r]]  # normals +y
    F = np.array(F, dtype=np.int64)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    assert np.all(n[:, 1] > 0)
    left = np.flatnonzero(V[F].mean(1)[:, 0] < 0)
    right = np.flatnonzero(V[F].mean(1)[:, 0] > 0)
    return V, F, left, right


def _pieces_collide(d_a, d_b, H=1.0, s=0.05):
    """2D cross-section z = const of the two mold pieces above the strip, with
    the vertical contact wall x = 0. Translate each along its direction and
    report whether it enters the other piece."""
    a = Polygon([(-1, 0), (0, 0), (0, H), (-1, H)])
    b = Polygon([(0, 0), (1, 0), (1, H), (0, H)])
    a_moved = translate(a, s * d_a[0], s * d_a[1])
    b_moved = translate(b, s * d_b[0], s * d_b[1])
    return a_moved.intersection(b).area > 1e-12 or b_moved.intersection(a).area > 1e-12


@pytest.mark.parametrize(
    "d_a,d_b",
    [((-0.5, 1.0, 0.0), (0.5, 1.0, 0.0)),  # pieces move apart
     ((0.5, 1.0, 0.0), (-0.5, 1.0, 0.0)),  # pieces move into each other
     ((0.0, 1.0, 0.0), (0.5, 1.0, 0.0)),
     ((0.3, 1.0, 0.0), (0.6, 1.0, 0.0))],  # both to +x: a runs into b
)
def test_shell_sign_matches_geometry(d_a, d_b):
    V, F, left, right = _strip()
    fs = make_facesets([d_a, d_b], [np.arange(len(F)), np.arange(len(F))])
    g = face_graph(F)
    labels = np.zeros(len(F), dtype=np.int64)
    labels[right] = 1
    collide = _pieces_collide(np.array(d_a) / np.linalg.norm(d_a), np.array(d_b) / np.linalg.norm(d_b))
    mold = SegmentationProblem(V, F, g, fs, EnergyOptions(shell="eq4"))
    c3 = SegmentationProblem(V, F, g, fs, EnergyOptions(shell="c3"))
    mill = SegmentationProblem(V, F, g, fs, EnergyOptions(shell="none"))
    v_mold = check_labeling(mold, labels).count
    v_c3 = check_labeling(c3, labels).count
    # Eq. 4 forbids the seam exactly when the pieces would collide
    assert (v_mold > 0) == collide
    assert check_labeling(mill, labels).count == 0
    if d_a == (0.5, 1.0, 0.0) and d_b == (-0.5, 1.0, 0.0):
        assert collide and v_mold > 0 and v_c3 == 0  # the wrong sign accepts an interlock
    if d_a == (-0.5, 1.0, 0.0):
        assert not collide and v_mold == 0 and v_c3 > 0  # and rejects a separable seam


def test_marked_face_cannot_touch_a_seam():
    V, F, left, right = _strip()
    g = face_graph(F)
    seam_face = int(left[np.argmax(V[F[left]].mean(1)[:, 0])])  # a left face on the seam
    fs = make_facesets([(0, 1, 0), (0, 1, 0.1)], [np.arange(len(F)), np.arange(len(F))], [[seam_face], []])
    p = SegmentationProblem(V, F, g, fs, EnergyOptions(shell="none"))
    labels = np.zeros(len(F), dtype=np.int64)
    labels[right] = 1
    v = check_labeling(p, labels)
    assert v.count >= 1 and np.isin(seam_face, v.seam_faces)
    # a marked face is fine away from seams
    labels[:] = 0
    assert check_labeling(p, labels).count == 0
    en = p.energy(labels)
    assert en.seam == 0 and en.label_cost == 1000.0


def test_energy_parts_hand_computed():
    V, F, left, right = _strip()
    g = face_graph(F)
    fs = make_facesets([(0, 1, 0), (0.1, 1, 0)], [np.arange(len(F)), np.arange(len(F))])
    p = SegmentationProblem(V, F, g, fs, EnergyOptions(shell="none", label_cost=7.0))
    labels = np.zeros(len(F), dtype=np.int64)
    labels[right] = 1
    en = p.energy(labels)
    assert en.seam == pytest.approx(1.0)  # one seam edge of length 1 at x = 0
    assert en.label_cost == 14.0 and en.hard_violations == 0 and en.total == pytest.approx(15.0)
