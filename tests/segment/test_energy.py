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


def _flat_edge():
    """Seam along +y on the plane z = 0: face i at x < 0, face j at x > 0, normals +z.
    Returns (t_i, t_j, edge vector along face i's winding)."""
    return np.array([[1.0, 0, 0]]), np.array([[-1.0, 0, 0]]), np.array([[0, 1.0, 0]])


def _unit(*v):
    v = np.asarray(v, dtype=np.float64)
    return (v / np.linalg.norm(v))[None]


def test_wall_shell_constraint_on_a_flat_seam():
    """Pulled apart: passes; pulled toward each other: fails; both tilted the same
    way (a wall along that direction): passes, though Eq. 4 fails there."""
    from segment.energy import wall_shell_fails

    ti, tj, ev = _flat_edge()
    left, right = _unit(-0.5, 0, 1), _unit(0.5, 0, 1)
    assert not wall_shell_fails(left, right, ti, tj, ev, 1e-9)[0]
    assert wall_shell_fails(right, left, ti, tj, ev, 1e-9)[0]
    assert not wall_shell_fails(right, right, ti, tj, ev, 1e-9)[0]
    assert float(right[0] @ tj[0]) < 0  # Eq. 4's d_a . t_j >= 0 fails for the same pair
    # a direction along the edge constrains nothing
    assert not wall_shell_fails(_unit(0, 1, 0), left, ti, tj, ev, 1e-9)[0]


def test_wall_shell_constraint_on_a_sphere():
    """Equator, +z above and -z below: passes; swapped: fails. A cap and the ring
    under it at 45 degrees latitude, both pulled up: passes (Eq. 4 fails)."""
    from segment.energy import wall_shell_fails

    # at (1, 0, 0): face i above (outward tangent -z), face j below (+z); normals +x;
    # n_i = t_i x w with w the edge along face i's winding
    ti, tj = np.array([[0, 0, -1.0]]), np.array([[0, 0, 1.0]])
    ev = np.array([[0, 1.0, 0]])
    assert np.allclose(np.cross(ti, ev / np.linalg.norm(ev)), [[1.0, 0, 0]])
    up, down = _unit(0, 0, 1), _unit(0, 0, -1)
    assert not wall_shell_fails(up, down, ti, tj, ev, 1e-9)[0]
    assert wall_shell_fails(down, up, ti, tj, ev, 1e-9)[0]
    c = np.sqrt(0.5)
    ti, tj = np.array([[c, 0, -c]]), np.array([[-c, 0, c]])
    assert np.allclose(np.cross(ti, ev), [[c, 0, c]])
    assert not wall_shell_fails(up, up, ti, tj, ev, 1e-9)[0]
    assert float(up[0] @ ti[0]) < 0  # Eq. 4's d_b . t_i >= 0 fails


def test_wall_shell_constraint_is_symmetric():
    """Swapping the two faces (and so the edge's winding) never changes the answer."""
    from segment.energy import wall_shell_fails

    rng = np.random.default_rng(3)
    k = 2000
    n1, n2 = rng.normal(size=(k, 3)), rng.normal(size=(k, 3))
    e = rng.normal(size=(k, 3))
    e /= np.linalg.norm(e, axis=1, keepdims=True)

    def tangent(n):  # in the plane orthogonal to e
        t = np.cross(n, e)
        return t / np.linalg.norm(t, axis=1, keepdims=True)

    ti, tj = tangent(n1), -tangent(n2)  # any two half-planes at the edge
    da, db = rng.normal(size=(k, 3)), rng.normal(size=(k, 3))
    da /= np.linalg.norm(da, axis=1, keepdims=True)
    db /= np.linalg.norm(db, axis=1, keepdims=True)
    a = wall_shell_fails(da, db, ti, tj, e, 1e-9)
    b = wall_shell_fails(db, da, tj, ti, -e, 1e-9)
    assert 0 < a.sum() < k
    np.testing.assert_array_equal(a, b)
