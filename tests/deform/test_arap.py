import numpy as np
from helpers.meshes import height_grid

from deform.arap import ArapOptions, ArapSolver, closest_rotations, constrain_rotations
from deform.deformation import deform_segments
from deform.remesh import remesh_violations
from deform.validate import check_height_field
from segment.geometry import face_graph, face_normals_areas

D = np.array([0.0, 0.0, 1.0])


def _dent(n=41, shear=0.15, width=0.1):
    """Height field z=0 over [0,1]^2 with a sheared bump that overhangs: where
    d(x')/dx < 0 the faces point down (d . n < 0 for d = +z)."""
    V, F = height_grid(n)
    r = np.linalg.norm(V[:, :2] - 0.5, axis=1)
    bump = np.exp(-((r / width) ** 2))
    V = V.copy()
    V[:, 0] += shear * bump
    V[:, 2] += 0.08 * bump
    return V, F


def _boundary_fixed(V, F):
    g = face_graph(F)
    fixed = np.zeros(len(V), bool)
    fixed[g.edges[~g.interior].ravel()] = True
    return fixed


def test_dent_is_removed_boundary_exact_small_displacement():
    V, F = _dent()
    N, _ = face_normals_areas(V, F)
    assert (N @ D < 0).sum() > 10  # really overhangs
    fixed = _boundary_fixed(V, F)
    res = ArapSolver(V, F, fixed).solve(direction=D, options=ArapOptions(max_iter=100, tol=1e-7))
    N2, _ = face_normals_areas(res.V, F)
    flipped_after = int((N2 @ D < -1e-9).sum())
    np.testing.assert_array_equal(res.V[fixed], V[fixed])  # boundary exactly in place
    disp = np.linalg.norm(res.V - V, axis=1).max()
    # bound: the bump's overhang is 0.05 in x; the fix must not move more than that scale
    assert disp < 0.15  # bound: no vertex moves more than the shear that made the overhang
    # remeshing removes whatever is left, so the segment passes the independent check
    rm = remesh_violations(res.V, F, D)
    assert check_height_field(res.V, rm.F, D).ok
    print("flipped after ARAP:", flipped_after, "max displacement:", disp)


def test_height_field_segment_unchanged():
    V, F = height_grid(15, lambda x, y: 0.1 * np.sin(2 * x) * np.cos(3 * y))
    seg = np.zeros(len(F), dtype=np.int64)
    out = deform_segments(V, F, seg, D[None])
    np.testing.assert_allclose(out.V, V, atol=1e-12)
    np.testing.assert_array_equal(out.F, F)
    assert out.segments[0].height_field and out.segments[0].flipped_before == 0
    # and ARAP itself leaves an undeformed height field at rest
    res = ArapSolver(V, F, _boundary_fixed(V, F)).solve(direction=D)
    np.testing.assert_allclose(res.V, V, atol=1e-10)


def test_remeshing_fixes_what_deformation_leaves():
    V, F = _dent(shear=0.25, width=0.1)
    fixed = _boundary_fixed(V, F)
    res = ArapSolver(V, F, fixed).solve(direction=D, options=ArapOptions(max_iter=2))
    N, _ = face_normals_areas(res.V, F)
    left = int((N @ D < 0).sum())
    assert left > 0  # two iterations are not enough: violations remain
    assert not check_height_field(res.V, F, D).ok
    rm = remesh_violations(res.V, F, D)
    assert rm.holes >= 1 and rm.failed_regions == 0
    chk = check_height_field(res.V, rm.F, D)
    assert chk.ok, chk
    N3, _ = face_normals_areas(res.V, rm.F)
    assert np.all(N3 @ D >= 0)


def test_unconstrained_energy_never_increases():
    V, F = height_grid(20, lambda x, y: 0.05 * np.sin(4 * x))
    fixed = np.zeros(len(V), bool)
    left = V[:, 0] < 1e-9
    right = V[:, 0] > 1 - 1e-9
    fixed[left | right] = True
    targets = V.copy()
    th = 0.6
    Rz = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    targets[right] = (V[right] - [1, 0, 0]) @ Rz.T + [1, 0, 0.3]
    solver = ArapSolver(V, F, fixed)
    res = solver.solve(direction=None, targets=targets, options=ArapOptions(max_iter=40, tol=1e-12))
    e = np.array(res.energy)
    assert len(e) > 5 and e[0] > 0
    assert np.all(np.diff(e) <= 1e-12 * e[0])
    np.testing.assert_allclose(res.V[fixed], targets[fixed])


def test_closest_rotation_and_constraint():
    rng = np.random.default_rng(0)
    S = rng.normal(size=(50, 3, 3))
    R = closest_rotations(S)
    np.testing.assert_allclose(np.einsum("mji,mjk->mik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-10)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    R2, c = constrain_rotations(R, n, D, margin=0.01)
    out = np.einsum("mij,mj->mi", R2, n) @ D
    assert np.all(out > 0)  # every rotated normal now faces d
    np.testing.assert_allclose(R2[~c], R[~c])  # unconstrained faces untouched
    assert c.any()


def test_fused_local_step_matches_svd_reference():
    """The numba local step (Newton on quaternions, warm start) equals SVD + constraint."""
    from deform.arap import _local_kernel

    rng = np.random.default_rng(1)
    V, F = height_grid(12)
    fixed = np.zeros(len(V), bool)
    solver = ArapSolver(V, F, fixed)
    # a strongly deformed state: the grid bent about y by up to ~170 degrees, plus noise
    th = 3.0 * (V[:, 0] - V[:, 0].min()) / np.ptp(V[:, 0])
    Vd = np.stack([np.sin(th) * 0.3 + V[:, 2] * np.sin(th), V[:, 1], np.cos(th) * 0.3 + V[:, 2] * np.cos(th)], 1)
    Vd += 0.005 * rng.normal(size=V.shape)
    Ed = Vd[solver.J] - Vd[solver.K]
    S = (solver.W[..., None] * solver.Erest).transpose(0, 2, 1) @ Ed
    R_ref = closest_rotations(S)
    R_ref_c, c_ref = constrain_rotations(R_ref, solver.N, D, 0.02)
    m = len(F)
    for warm in (False, True):
        Q = np.tile([1.0, 0, 0, 0], (m, 1))
        R = np.empty((m, 3, 3))
        c = np.zeros(m, bool)
        for _ in range(2 if warm else 1):  # warm: second call starts from the first's quaternions
            _local_kernel(Vd, solver.J, solver.K, solver.W, solver.Erest, solver.N, D, True, 0.02, 40, Q, R, c)
        np.testing.assert_allclose(R, R_ref_c, atol=1e-7)
        np.testing.assert_array_equal(c, c_ref)
    assert c_ref.any() and (~c_ref).any()


def test_remeshing_refuses_a_fill_beyond_the_tolerance():
    """The same dent without deformation: the fill of its hole cuts the bump's
    top off (0.08 high). Within a tolerance of 0.2 the hole is filled; with 0.01
    it is left as it is and counted as failed, so no part of the input vanishes."""
    V, F = _dent(shear=0.25, width=0.1)
    filled = remesh_violations(V, F, D, rest=V, max_fill_distance=0.2)
    assert filled.holes >= 1 and filled.failed_regions == 0 and check_height_field(V, filled.F, D).ok
    kept = remesh_violations(V, F, D, rest=V, max_fill_distance=0.01)
    assert kept.holes == 0 and kept.failed_regions >= 1
    np.testing.assert_array_equal(kept.F, F)


def _ray_heights(V, F, xy):
    """Height of the first surface hit by rays from above at xy (k, 2): the upper envelope."""
    import trimesh

    m = trimesh.Trimesh(V, F, process=False)
    origins = np.column_stack([xy, np.full(len(xy), 10.0)])
    loc, ray, _ = m.ray.intersects_location(origins, np.tile([0.0, 0.0, -1.0], (len(xy), 1)), multiple_hits=True)
    top = np.full(len(xy), -np.inf)
    np.maximum.at(top, ray, loc[:, 2])
    return top


def test_remeshing_follows_the_upper_envelope_of_a_fold():
    """A sheared bump overhangs on one side of a rippled sheet (ripple amplitude
    0.01). A piece pulled along +z only touches the surface's upper envelope,
    so the fill keeps the ripples of the hole it replaces: over the new faces
    the fill's height is within a quarter of the ripple of the envelope's (ray
    casts) at the median, where a fill through the hole's boundary alone is
    off by about half of it. Only a band along the fold's edge, where the
    envelope drops, is bridged."""
    import trimesh

    V, F = height_grid(61)
    r = np.linalg.norm(V[:, :2] - 0.5, axis=1)
    bump = np.exp(-((r / 0.15) ** 2))
    V = V.copy()
    V[:, 0] += 0.3 * bump
    V[:, 2] += 0.08 * bump + 0.01 * np.sin(40 * V[:, 1])
    rm = remesh_violations(V, F, D)
    assert rm.holes >= 1 and rm.failed_regions == 0 and check_height_field(V, rm.F, D).ok
    old = set(map(tuple, np.sort(F, 1).tolist()))
    new = np.array([tuple(sorted(t)) not in old for t in rm.F.tolist()])
    xy = 0.5 + np.random.default_rng(0).uniform(-0.3, 0.3, (4000, 2))
    origins = np.column_stack([xy, np.full(len(xy), 10.0)])
    tri, ray, loc = trimesh.Trimesh(V, rm.F, process=False).ray.intersects_id(
        origins, np.tile([0.0, 0.0, -1.0], (len(xy), 1)), multiple_hits=False, return_locations=True)
    on_fill = new[tri]
    assert on_fill.sum() > 100
    err = np.abs(loc[on_fill, 2] - _ray_heights(V, F, xy[ray[on_fill]]))
    assert np.median(err) < 0.0025
    N, _ = face_normals_areas(V, rm.F)
    assert np.all(N[new] @ D > 0)


def test_a_non_convex_hole_keeps_its_boundary_and_every_envelope_vertex():
    """An L-shaped hole with a vertex next to its notch: a Delaunay
    triangulation of the points loses the notch's edge, so the fill falls
    back to splitting the boundary's own triangulation. Either way the fill
    covers exactly the polygon, counter-clockwise, through every interior
    vertex no face lies above, and not through the one under a higher face."""
    from shapely import Polygon, constrained_delaunay_triangles

    from deform.remesh import _orient2d, envelope_fill

    ring = np.array([[0, 0], [2, 0], [2, 1], [1.05, 1], [1.05, 2], [0, 2]], float)
    inner = np.array([[0.5, 0.5], [1.5, 0.5], [0.5, 1.5], [1.0, 1.1], [1.03, 0.97], [0.52, 0.52]])
    uv = np.vstack([ring, inner])
    V = np.column_stack([uv, 0.1 * np.sin(uv[:, 0] + 2 * uv[:, 1])])
    V[11, 2] = -1.0  # under the face around (0.5, 0.5): hidden from above
    loop = np.arange(6)
    poly = Polygon(ring)
    index = {tuple(p): i for i, p in enumerate(ring.tolist())}
    bf = np.array([[index[tuple(c)] for c in np.asarray(t.exterior.coords)[:3].tolist()]
                   for t in constrained_delaunay_triangles(poly).geoms])
    bf = np.where((_orient2d(uv, bf) < 0)[:, None], bf[:, ::-1], bf)
    region = np.array([[0, 1, 6], [1, 7, 6], [0, 6, 5], [6, 8, 5], [1, 2, 7], [7, 2, 3], [6, 7, 10], [7, 3, 10],
                       [6, 10, 9], [10, 3, 9], [9, 3, 4], [8, 9, 4], [5, 8, 4], [6, 9, 8], [0, 1, 11]])
    frame = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    T = envelope_fill(V, region, loop, frame, D, bf, poly.area)
    a2 = _orient2d(uv, T)
    assert (a2 > 0).all()
    assert abs(0.5 * a2.sum() - poly.area) < 1e-12
    assert set(np.unique(T)) == set(range(11))


def _three_segment_sphere():
    """An icosphere cut in three segments with tilted directions: each has flipped faces."""
    import trimesh

    m = trimesh.creation.icosphere(3)
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    c = V[F].mean(1)
    seg = np.where(c[:, 2] > 0.3, 0, np.where(c[:, 0] > 0, 1, 2)).astype(np.int64)
    Dn = np.array([[0.5, 0.0, 1.0], [1.0, 0.4, -0.3], [-1.0, -0.2, -0.5]])
    return V, F, seg, Dn / np.linalg.norm(Dn, axis=1, keepdims=True)


def test_segments_deformed_in_workers_give_the_same_result():
    """Three segments of a sphere, pulled along tilted directions so that each has
    flipped faces to fix: two forked workers (numba's serial kernels) give the
    one-process result (its parallel kernels), also after those kernels ran here."""
    V, F, seg, Dn = _three_segment_sphere()
    one = deform_segments(V, F, seg, Dn, ArapOptions(max_iter=10))
    two = deform_segments(V, F, seg, Dn, ArapOptions(max_iter=10), workers=2)
    assert all(s.flipped_before for s in one.segments) and any(s.arap_iterations > 1 for s in one.segments)
    np.testing.assert_array_equal(two.V, one.V)
    np.testing.assert_array_equal(two.F, one.F)
    np.testing.assert_array_equal(two.segment_of_face, one.segment_of_face)
    assert two.segments == one.segments and [s.id for s in two.segments] == [0, 1, 2]


def test_memo_reuses_unchanged_segments_and_gives_the_same_result():
    """The sphere's three segments deformed with a memo, then the labeling with
    segments 1 and 2 swapped in number and segment 0 pulled along another
    direction: the two renumbered segments come from the memo (one new entry),
    and every result equals a deformation without memo."""
    V, F, seg, Dn = _three_segment_sphere()
    memo: dict = {}
    opts = ArapOptions(max_iter=10)
    first = deform_segments(V, F, seg, Dn, opts, memo=memo)
    assert len(memo) == 3
    seg2 = np.where(seg == 1, 2, np.where(seg == 2, 1, seg))
    D2 = np.array([[0.3, 0.3, 1.0] / np.linalg.norm([0.3, 0.3, 1.0]), Dn[2], Dn[1]])
    second = deform_segments(V, F, seg2, D2, opts, memo=memo)
    assert len(memo) == 4  # only segment 0, with its new direction, was solved
    for got, s, D in ((first, seg, Dn), (second, seg2, D2)):
        ref = deform_segments(V, F, s, D, opts)
        np.testing.assert_array_equal(got.V, ref.V)
        np.testing.assert_array_equal(got.F, ref.F)
        np.testing.assert_array_equal(got.segment_of_face, ref.segment_of_face)
        assert got.segments == ref.segments
    assert [s.id for s in second.segments] == [0, 1, 2]
