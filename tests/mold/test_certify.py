"""The verdict from the outputs alone (mold.certify): it passes a sound mold and
fails each kind of unusable one with the right reason."""

import numpy as np
import pytest
import trimesh
from helpers.meshes import fold_surface

from mold.assembly import AssemblyOptions, build_assembly
from mold.certify import certify, check_height_fields, check_pieces, check_shell, deviation
from mold.pieces import Solid


def _sphere(subdivisions=3, radius=1.0):
    m = trimesh.creation.icosphere(subdivisions, radius=radius)
    return np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)


def _halves(V, F):
    n = trimesh.Trimesh(V, F, process=False).face_normals
    seg = (n[:, 2] < 0).astype(np.int64)  # 0: upper half (+z), 1: lower half (-z)
    return seg, np.array([[0.0, 0, 1], [0, 0, -1]])


def _box(lo, hi):
    b = trimesh.creation.box(bounds=[lo, hi])
    return Solid(np.asarray(b.vertices), np.asarray(b.faces, dtype=np.int64))


def test_two_piece_sphere_mold_is_manufacturable():
    V, F = _sphere()
    seg, D = _halves(V, F)
    asm = build_assembly(V, F, seg, D, AssemblyOptions("mold", wall=0.3), cast_closed=True)
    v = certify(V, F, V, F, seg, D, asm.solids, "mold", 0.01 * 2 * np.sqrt(3), cast_closed=True)
    assert v.manufacturable, [r.detail for r in v.reasons]
    m = v.measured
    assert m["deviation"]["max_deviation"] < 1e-12
    assert m["shell"]["violating_edges"] == 0 and m["shell"]["seam_edges"] > 0
    assert sorted(m["pieces"]["removal"]["order"]) == [0, 1]
    assert m["pieces"]["cavity"]["relative_difference"] < 1e-4


def test_missing_limb_fails_on_deviation_where_the_limb_was():
    V, F = _sphere()
    limb = trimesh.creation.box(bounds=[[0.9, -0.1, -0.1], [2.0, 0.1, 0.1]])
    V0 = np.concatenate([V, limb.vertices])
    F0 = np.concatenate([F, np.asarray(limb.faces) + len(V)])
    seg, D = _halves(V, F)
    v = certify(V0, F0, V, F, seg, D, None, "mold", 0.05, cast_closed=True)
    assert not v.manufacturable
    (r,) = [r for r in v.reasons if r.check == "deviation"]
    assert r.where["on"] == "input" and r.where["point"][0] > 1.5  # at the limb's far end
    # the limb's far corners (2, +-0.1, +-0.1) lie sqrt(4.02) - 1 from the unit sphere (a bit more from its mesh)
    assert 1.005 < v.measured["deviation"]["input_to_cast"] < 1.02


def test_deviation_is_exact_for_a_shifted_plane():
    x = np.linspace(0, 1, 11)
    X, Y = np.meshgrid(x, x, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    F = _grid_faces(11)
    d = deviation(V, F, V + [0, 0, 0.03], F)
    assert abs(d.distance - 0.03) < 1e-12 and abs(d.input_to_cast - d.cast_to_input) < 1e-12


@pytest.mark.parametrize("keyed", [True, False])
def test_deviation_of_a_moved_surface_skips_nothing_it_needs(monkeypatch, keyed):
    """``moved=True`` skips faces whose corners moved less than the maximum
    found; on a sphere with a bump pushed out, a hole filled differently and
    every other vertex jittered, it gives the full measurement's numbers
    (triangles matched by one integer key, and by rows as on huge meshes)."""
    import mold.certify

    if not keyed:
        monkeypatch.setattr(mold.certify, "_KEY_VERTICES", 0)
    V, F = _sphere(4)
    rng = np.random.default_rng(3)
    W = V + rng.normal(scale=1e-4, size=V.shape)
    bump = V[:, 0] > 0.9
    W[bump] *= 1.08
    # refill the fan around vertex 0 (its faces swapped for a fan from a neighbour)
    ring = F[(F == 0).any(1)]
    keep = F[~(F == 0).any(1)]
    nb = ring[ring != 0].reshape(-1, 2)
    pivot = nb[0, 0]
    fan = np.array([[pivot, a, b] for a, b in nb if pivot not in (a, b)])
    G = np.concatenate([keep, fan])
    full = deviation(V, F, W, G)
    fast = deviation(V, F, W, G, moved=True)
    assert fast.distance == full.distance and fast.on == full.on
    assert fast.input_to_cast == full.input_to_cast and fast.cast_to_input == full.cast_to_input
    assert np.array_equal(fast.point, full.point)
    assert 0.07 < full.distance < 0.09  # the bump, 8% of the unit radius
    # not moved at all: the distances are rounding, not 0, and both agree on them (a bound of
    # exactly 0 would skip every face and measure 0)
    full, fast = deviation(V, F, V.copy(), F), deviation(V, F, V.copy(), F, moved=True)
    assert fast.distance == full.distance > 0.0


def _grid_faces(n):
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, e = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    return np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, e], -1).reshape(-1, 3)])


def test_overlapping_pieces_fail():
    a, b = _box([0, 0, 0], [1, 1, 1]), _box([0.5, 0, 0], [1.5, 1, 1])
    reasons, measured = check_pieces([a, b], np.array([[0, 0, 1.0], [0, 0, 1.0]]), _box([5, 5, 5], [6, 6, 6]),
                                     False, "mill", 3.0)
    assert [r.check for r in reasons] == ["overlap"]
    assert abs(measured["overlaps"][0]["volume"] - 0.5) < 1e-5
    # as mold pieces they cannot be separated either, whatever their directions
    reasons, _ = check_pieces([a, b], np.array([[-1.0, 0, 0], [1.0, 0, 0]]), _box([5, 5, 5], [6, 6, 6]),
                              False, "mold", 3.0)
    assert sorted(r.check for r in reasons) == ["overlap", "removal", "removal"]


def test_piece_blocked_by_a_thin_wall_fails_on_removal():
    """A bar of the cast 0.02 wide crosses above the piece from far outside: no
    face centroid of either lies over the other (sampled rays miss it), yet the
    piece cannot be pulled up."""
    piece, bar = _box([0, 0, 0], [1, 1, 1]), _box([-2.0, 0.49, 2.0], [3.0, 0.51, 2.01])
    reasons, measured = check_pieces([piece], np.array([[0, 0, 1.0]]), bar, True, "mold", 5.0)
    removal = [r for r in reasons if r.check == "removal"]
    assert len(removal) == 1 and removal[0].where["piece"] == 0 and "the cast" in removal[0].detail
    assert measured["removal"]["order"] == [] and measured["removal"]["blocked_by_cast"] == [True]
    free, _ = check_pieces([piece], np.array([[0, 0, -1.0]]), bar, True, "mold", 5.0)  # pulled down instead
    assert "removal" not in {r.check for r in free}


def test_c2_fold_fails():
    V, F = fold_surface()
    reasons, measured = check_height_fields(V, F, np.zeros(len(F), dtype=np.int64), np.array([[0, 0, 1.0]]))
    assert "c2" in {r.check for r in reasons}
    assert measured["segments"][0]["overlapping"] > 0


def test_shell_violation_is_found_on_a_flat_seam():
    """Flat strip y = 0 (normals +y) split at x = 0.5: directions tilted towards
    each other interlock the pieces (Eq. 4 fails), tilted apart they come off."""
    V = np.array([[0, 0, 0], [0.5, 0, 0], [1, 0, 0], [0, 0, 1], [0.5, 0, 1], [1, 0, 1]], dtype=float)
    F = np.array([[0, 3, 1], [1, 3, 4], [1, 4, 2], [2, 4, 5]], dtype=np.int64)
    seg = np.array([0, 0, 1, 1])
    apart = np.array([[-1, 1, 0], [1, 1, 0]]) / np.sqrt(2)
    assert check_shell(V, F, seg, apart)[1]["violating_edges"] == 0
    reasons, measured = check_shell(V, F, seg, apart[::-1])
    assert measured["violating_edges"] == 1
    (edge,) = reasons[0].where["edges"]  # each violating edge is named, with its faces and midpoint
    assert sorted(edge["faces"]) == [1, 2] and edge["midpoint"] == [0.5, 0.0, 0.5]


def test_two_bodies_leave_two_cavities_and_pass():
    """Two separate spheres, each in two halves: the pieces' union encloses two
    voids, which together equal the cast (a single-cavity check would fail)."""
    V1, F1 = _sphere(2)
    V = np.concatenate([V1, V1 + [10.0, 0, 0]])
    F = np.concatenate([F1, F1 + len(V1)])
    n = trimesh.Trimesh(V, F, process=False).face_normals
    seg = (n[:, 2] < 0).astype(np.int64) + 2 * (np.arange(len(F)) >= len(F1))
    D = np.array([[0.0, 0, 1], [0, 0, -1], [0, 0, 1], [0, 0, -1]])
    asm = build_assembly(V, F, seg, D, AssemblyOptions("mold", wall=0.3), cast_closed=True)
    v = certify(V, F, V, F, seg, D, asm.solids, "mold", 0.1, cast_closed=True)
    assert v.manufacturable, [r.detail for r in v.reasons]
    assert v.measured["pieces"]["cavity"]["relative_difference"] < 1e-4
    assert asm.cavity is not None and asm.cavity["relative_difference"] < 1e-4


def test_cap_and_ring_pulled_the_same_way_make_a_mold():
    """A sphere cut at 45 degrees latitude and at the equator: cap and ring both
    pulled up, the bottom down. Eq. 4 (walls along the normal) fails on the
    upper seam, yet a wall along +z lets cap and ring slide apart: the shell
    check passes and the exact piece checks agree."""
    V, F = _sphere(subdivisions=3)
    c = V[F].mean(1)
    z = c[:, 2] / np.linalg.norm(c, axis=1)
    seg = np.where(z > np.sqrt(0.5), 0, np.where(z > 0, 1, 2)).astype(np.int64)
    D = np.array([[0.0, 0, 1], [0, 0, 1], [0, 0, -1]])
    asm = build_assembly(V, F, seg, D, AssemblyOptions("mold", wall=0.3), cast_closed=True)
    v = certify(V, F, V, F, seg, D, asm.solids, "mold", 0.01 * 2 * np.sqrt(3), cast_closed=True)
    shell = v.measured["shell"]
    assert shell["violating_edges"] == 0 and shell["eq4_normal_wall_edges"] > 0
    assert v.manufacturable, [r.detail for r in v.reasons]
    # the cap and the ring come apart along +z with a wall between them
    assert asm.walls is not None and asm.walls.line_edges[:2].sum() == 0


def test_a_cast_left_open_by_the_deformation_fails_without_crashing():
    """The input is closed but the cast lost a face (a remeshing gone wrong):
    the pieces are still built, and the verdict names the open cast."""
    V, F = _sphere()
    seg, D = _halves(V, F)
    Fo, so = F[1:], seg[1:]
    asm = build_assembly(V, Fo, so, D, AssemblyOptions("mold", wall=0.3), cast_closed=True)
    assert asm.cavity is None and asm.cast_overlap == []
    v = certify(V, F, V, Fo, so, D, asm.solids, "mold", 0.01 * 2 * np.sqrt(3), cast_closed=True)
    assert not v.manufacturable
    assert [r.check for r in v.reasons if r.check == "cast"] == ["cast"]
