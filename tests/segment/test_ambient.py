"""Ambient occlusion / accessibility for hidden seams, and the numba ray caster."""

import numpy as np
import trimesh

from segment.ambient import RayCaster, accessibility


def test_raycaster_matches_trimesh():
    s = trimesh.creation.torus(1.0, 0.3)
    V, F = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    rng = np.random.default_rng(3)
    O = rng.uniform(-1.5, 1.5, size=(3000, 3))
    D = rng.normal(size=(3000, 3))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    ours = RayCaster(V, F).any_hit(O, D)
    ref = s.ray.intersects_any(O, D)
    assert ours.mean() > 0.2
    np.testing.assert_array_equal(ours, ref)
    # tmax: rays from the centre of the hole towards the tube stop before it
    o = np.zeros((1, 3))
    d = np.array([[1.0, 0, 0]])
    assert RayCaster(V, F).any_hit(o, d, tmax=2.0)[0] and not RayCaster(V, F).any_hit(o, d, tmax=0.5)[0]


def test_accessibility_convex_is_one_and_enclosed_is_zero():
    outer = trimesh.creation.icosphere(2, radius=2.0)
    inner = trimesh.creation.icosphere(2, radius=1.0)
    V = np.concatenate([outer.vertices, inner.vertices])
    F = np.concatenate([outer.faces, inner.faces + len(outer.vertices)]).astype(np.int64)
    acc = accessibility(V, F, rays=16, rng=np.random.default_rng(0))
    n_out = len(outer.faces)
    np.testing.assert_allclose(acc[:n_out], 1.0)  # convex outside: every ray escapes
    np.testing.assert_allclose(acc[n_out:], 0.0)  # enclosed: every ray hits the outer sphere


def test_accessibility_is_low_in_a_slot():
    # a box with a narrow deep slot cut into its top: slot floor faces see little sky
    import manifold3d as m3d

    body = m3d.Manifold.cube([4.0, 4.0, 4.0], center=True) - m3d.Manifold.cube([0.4, 6.0, 3.0]).translate(
        [-0.2, -3.0, -0.5]
    )
    mesh = body.to_mesh()
    V, F = np.asarray(mesh.vert_properties[:, :3], dtype=np.float64), np.asarray(mesh.tri_verts, dtype=np.int64)
    acc = accessibility(V, F, rays=64, rng=np.random.default_rng(1))
    C = V[F].mean(1)
    N = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    floor = (np.abs(C[:, 2] + 0.5) < 1e-6) & (N[:, 2] > 0)
    top = np.abs(C[:, 2] - 2.0) < 1e-6
    assert floor.any() and top.any()
    assert acc[floor].mean() < 0.35 and acc[top].mean() > 0.99


def test_enter_only_and_tmin():
    s = trimesh.creation.icosphere(3)
    rc = RayCaster(np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64))
    d = np.array([[0.0, 0, 1]])
    inside, outside = np.zeros((1, 3)), np.array([[0.0, 0, -3]])
    assert rc.any_hit(inside, d)[0] and not rc.any_hit(inside, d, enter_only=True)[0]  # leaves, never enters
    assert rc.any_hit(outside, d, enter_only=True)[0]  # enters the sphere at z = -1
    assert not rc.any_hit(outside, d, tmin=4.5)[0]  # both crossings (t = 2, 4) are before tmin
    assert rc.any_hit(outside, d, tmin=3.0)[0] and not rc.any_hit(outside, d, tmin=3.0, enter_only=True)[0]
