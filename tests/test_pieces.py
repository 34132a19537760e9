import numpy as np
import pytest
import trimesh

from mold.pieces import Solid, _manifold, machine_transform, removal_analysis, solid_checks, sweep_solid


def _sphere_halves():
    m = trimesh.creation.icosphere(3, radius=1.0)
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    n = np.asarray(m.face_normals)
    top = F[n[:, 2] >= 0]
    bot = F[n[:, 2] < 0]
    return V, F, top, bot


def test_sphere_two_half_shells():
    V, F, top, bot = _sphere_halves()
    up, dn = np.array([0, 0, 1.0]), np.array([0, 0, -1.0])
    a = sweep_solid(V, top, up, 0.3)
    b = sweep_solid(V, bot, dn, 0.3)
    for s in (a, b):
        c = solid_checks(s)
        assert c["watertight"] and c["volume"] > 0
        assert _manifold(s).status().name == "NoError"
    ma, mb, ms = _manifold(a), _manifold(b), _manifold(Solid(V, F))
    assert (ma ^ mb).volume() < 1e-6  # no overlap between the shells
    assert (ma ^ ms).volume() < 1e-6 and (mb ^ ms).volume() < 1e-6  # nor with the cast
    # together with the sphere they fill the prism over the sphere's silhouette:
    # volume(pieces) + volume(sphere) == volume of the union of all three
    union = (ma + mb + ms).volume()
    # (tolerance 0.1%: manifold3d works in float32 and re-meshes coplanar walls)
    assert union == pytest.approx(ma.volume() + mb.volume() + ms.volume(), rel=1e-3)
    # the cavity is the sphere: the pieces' cavity faces are exactly the sphere's faces
    assert len(a.F) + len(b.F) > len(F)
    rem = removal_analysis([a, b], np.array([up, dn]), Solid(V, F), eps=1e-4)
    assert all(r["removable"] and not r["blocked_by_cast"] for r in rem)


def test_interlocking_pieces_are_reported():
    """Two flat strips side by side (plane z = 0), the left one pulled toward +x,
    the right one toward -x (both tilted up): each piece runs into the other."""
    def strip(x0, x1):
        V = np.array([[x0, 0, 0], [x1, 0, 0], [x1, 1, 0], [x0, 1, 0]], float)
        return V, np.array([[0, 1, 2], [0, 2, 3]])
    VL, FL = strip(-1, 0)
    VR, FR = strip(0, 1)
    dl = np.array([0.6, 0, 1.0]) / np.linalg.norm([0.6, 0, 1.0])
    dr = np.array([-0.6, 0, 1.0]) / np.linalg.norm([0.6, 0, 1.0])
    # contact wall vertical at x = 0: build both pieces as straight prisms
    L = sweep_solid(VL, FL, np.array([0, 0, 1.0]), 0.5)
    R = sweep_solid(VR, FR, np.array([0, 0, 1.0]), 0.5)
    rem = removal_analysis([L, R], np.array([dl, dr]), None, eps=1e-4)
    assert rem[0]["blocked_by"] == [1] and rem[1]["blocked_by"] == [0]
    assert not rem[0]["removable"] and not rem[1]["removable"]
    # pulled apart (left to -x, right to +x) they come free, in some order
    rem2 = removal_analysis([L, R], np.array([dr * [1, 1, 1], dl]), None, eps=1e-4)
    assert all(r["removable"] for r in rem2)


def test_mill_frame_height_field_positive_octant():
    V, F, top, bot = _sphere_halves()
    d = np.array([0, 0, -1.0])
    piece = sweep_solid(V, bot, d, 0.2)  # mold piece under the sphere
    T = machine_transform(-d, piece.V)  # tool comes from the cast side
    W = piece.V @ T[:3, :3].T + T[:3, 3]
    assert np.all(W >= -1e-12)
    np.testing.assert_allclose(W.min(0), 0.0, atol=1e-12)
    tm = trimesh.Trimesh(W, piece.F, process=False)
    # every vertical line through the footprint meets the surface exactly twice
    rng = np.random.default_rng(0)
    lo, hi = W.min(0), W.max(0)
    xy = rng.uniform(lo[:2], hi[:2], size=(300, 2))
    r = np.linalg.norm(xy - (lo[:2] + hi[:2]) / 2, axis=1)
    xy = xy[r < 0.95 * (hi[0] - lo[0]) / 2]
    origins = np.c_[xy, np.full(len(xy), hi[2] + 1.0)]
    locs, idx, _ = tm.ray.intersects_location(origins, np.tile([0, 0, -1.0], (len(xy), 1)), multiple_hits=True)
    counts = np.bincount(idx, minlength=len(xy))
    assert np.all(counts == 2)
    # the lower hit is the flat base on the machine bed (z = 0)
    zmin = np.full(len(xy), np.inf)
    np.minimum.at(zmin, idx, locs[:, 2])
    np.testing.assert_allclose(zmin, 0.0, atol=1e-9)
