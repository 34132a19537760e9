"""Direction tilts after deformation (deform.tilt)."""

import numpy as np
import trimesh

from deform.tilt import tilt_directions


def _sphere_cut(axis):
    """An icosphere split into the hemisphere around ``axis`` (segment 0) and the rest."""
    m = trimesh.creation.icosphere(3)
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    seg = (m.face_normals @ a <= 0).astype(np.int64)
    return V, F, seg, a, np.asarray(m.face_normals)


def test_a_hemisphere_leaning_five_degrees_is_tilted_upright():
    """Pulled along +z, a hemisphere around an axis 5.7 degrees off has faces past
    vertical; the tilt finds a direction every face faces, within 10 degrees."""
    V, F, seg, a, N = _sphere_cut([0.1, 0.0, 1.0])
    D = np.array([[0.0, 0, 1], -a])
    assert (N[seg == 0] @ D[0]).min() < 0
    t = tilt_directions(V, F, seg, D)
    assert [x["segment"] for x in t.tilted] == [0]
    assert (N[seg == 0] @ t.directions[0]).min() > 0
    assert np.degrees(np.arccos(t.directions[0] @ D[0])) <= 10.0 + 1e-9
    np.testing.assert_allclose(np.linalg.norm(t.directions, axis=1), 1.0)
    np.testing.assert_array_equal(t.directions[1], D[1])  # already a height field: untouched


def test_no_tilt_where_none_within_the_limit_works():
    """A hemisphere 30 degrees off cannot be fixed by 10 degrees: nothing changes."""
    V, F, seg, a, N = _sphere_cut([0.577, 0.0, 1.0])
    D = np.array([[0.0, 0, 1], -a])
    t = tilt_directions(V, F, seg, D)
    assert t.tilted == [] and np.array_equal(t.directions, D)


def test_the_tilt_program_skips_only_faces_that_cannot_bind():
    """_best_tilt drops faces whose d . n is too high to be the minimum after any
    tilt within the limit; the best smallest d . n is the full program's."""
    from scipy.optimize import linprog

    from deform.tilt import _best_tilt
    from segment.geometry import projection_frame

    rng = np.random.default_rng(5)
    d = np.array([0.0, 0.0, 1.0])
    N = rng.normal(size=(5000, 3)) + [0.6, 0.2, 2.0]  # a cap leaning towards +x, some faces past vertical
    N /= np.linalg.norm(N, axis=1)[:, None]
    N = N[N @ d > -0.08]
    for deg in (1.0, 5.0, 10.0):
        R = projection_frame(d)
        r = np.tan(np.deg2rad(deg)) / np.sqrt(2.0)
        A = np.column_stack([-(N @ R[0]), -(N @ R[1]), np.ones(len(N))])
        full = linprog([0.0, 0.0, -1.0], A_ub=A, b_ub=N @ d, bounds=[(-r, r), (-r, r), (None, None)], method="highs")
        w = _best_tilt(N, d, np.deg2rad(deg))
        a, b, _ = full.x
        wf = d + a * R[0] + b * R[1]
        wf /= np.linalg.norm(wf)
        assert (N @ w).min() > (N @ d).min()  # the tilt helps
        assert abs((N @ w).min() - (N @ wf).min()) < 1e-9


def _flat_seam(lean_deg):
    """A flat 10 x 10 grid in z = 0 split at x = 0: segment 0 (x < 0) pulled
    along +z leaning ``lean_deg`` towards +x, segment 1 straight up."""
    x, y = np.meshgrid(np.linspace(-1, 1, 11), np.linspace(-1, 1, 11), indexing="ij")
    V = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]
    k = np.arange(121).reshape(11, 11)[:-1, :-1].ravel()
    F = np.r_[np.c_[k, k + 11, k + 12], np.c_[k, k + 12, k + 1]].astype(np.int64)
    seg = (V[F].mean(1)[:, 0] > 0).astype(np.int64)
    t = np.deg2rad(lean_deg)
    return V, F, seg, np.array([[np.sin(t), 0.0, np.cos(t)], [0.0, 0.0, 1.0]])


def test_a_seam_that_no_wall_opens_is_opened_by_a_small_tilt():
    """Leaning 3 degrees towards its neighbour, segment 0 cannot leave past it
    (Eq. 4: d_0 . t_1 < 0, and no tilted wall helps while segment 1 goes
    straight up): the shell pass tilts it upright or beyond, every face still
    facing it, and the seam then passes the verdict's check."""
    from mold.certify import check_shell

    V, F, seg, D = _flat_seam(3.0)
    assert check_shell(V, F, seg, D)[0]  # 10 violating seam edges
    t = tilt_directions(V, F, seg, D)
    assert [x["segment"] for x in t.tilted] == [0]
    row = t.tilted[0]
    assert row["shell_edges_before"] == 10 and row["shell_edges_after"] == 0
    assert t.directions[0] @ [1.0, 0, 0] <= 1e-12 and t.directions[0][2] > 0
    assert row["degrees"] <= 10.0 + 1e-9
    assert check_shell(V, F, seg, t.directions)[0] == []
    np.testing.assert_array_equal(t.directions[1], D[1])


def test_a_seam_beyond_the_tilt_limit_stays_and_is_still_reported():
    from mold.certify import check_shell

    V, F, seg, D = _flat_seam(20.0)
    t = tilt_directions(V, F, seg, D)
    assert t.tilted == [] and np.array_equal(t.directions, D)
    assert check_shell(V, F, seg, t.directions)[0]
