"""Pour orientation, sprue and vents: persistence on hand-made heights, and
molds whose channels are checked from the written pieces."""

import json

import numpy as np
import pytest
import trimesh
from helpers.meshes import height_grid, written_pieces

from mold.pieces import Solid, cavity_check, signed_volume, to_manifold
from mold.pour import _persistence, persistent_maxima
from pipeline.meshio import clean_mesh
from pipeline.params import JobParams
from pipeline.run import run_pipeline


def test_persistence_of_a_path_by_hand():
    """Heights 3, 1, 2, 0, 5 along a path: 5 is the top; 3 dies at 0 when it
    meets 5 (persistence 3); 2 dies at 1 when it meets 3 (persistence 1)."""
    h = np.array([3.0, 1.0, 2.0, 0.0, 5.0])
    indptr = np.array([0, 1, 3, 5, 7, 8])
    adj = np.array([1, 0, 2, 1, 3, 2, 4, 3])
    pers = _persistence(np.argsort(-h, kind="stable"), h, indptr, adj)
    np.testing.assert_array_equal(pers, [3.0, -1.0, 1.0, -1.0, np.inf])


def _two_bumps(noise=0.0):
    """A sheet with bumps of height 1.0 at x = 0.3 and 0.6 at x = 0.7 over a
    saddle of about 0.1 between them, plus noise."""
    V, F = height_grid(81)
    x, y = V[:, 0], V[:, 1]
    z = np.exp(-((x - 0.3) ** 2 + (y - 0.5) ** 2) / 0.01) + 0.6 * np.exp(-((x - 0.7) ** 2 + (y - 0.5) ** 2) / 0.01)
    z += noise * np.random.default_rng(1).standard_normal(len(z))
    V = V.copy()
    V[:, 2] = z
    return V, F


def test_the_lower_bump_is_an_air_trap_and_noise_is_not():
    V, F = _two_bumps(noise=1e-3)
    mx = persistent_maxima(V, F, np.array([0.0, 0.0, 1.0]), min_persistence=0.05)
    assert len(mx.tops) == 1 and np.allclose(V[mx.tops[0], :2], [0.3, 0.5], atol=0.02)
    assert len(mx.vents) == 1 and np.allclose(V[mx.vents[0], :2], [0.7, 0.5], atol=0.02)
    # persistence: the lower peak (0.6) minus the saddle's height on the best path between them
    xs = np.linspace(0.3, 0.7, 2001)
    saddle = (np.exp(-((xs - 0.3) ** 2) / 0.01) + 0.6 * np.exp(-((xs - 0.7) ** 2) / 0.01)).min()
    assert mx.persistence[0] == pytest.approx(0.6 - saddle, abs=0.01)
    # every noisy wiggle is a maximum of the sheet, and none of them persists
    assert len(persistent_maxima(V, F, np.array([0.0, 0.0, 1.0]), min_persistence=0.0).vents) > 10


def _open_to_the_outside(solids, channel, reach):
    """A ray from the channel's start on the cast along its axis meets none of the
    pieces as written, and its far end is outside all of them."""
    import manifold3d as m3d

    union = m3d.Manifold.batch_boolean([to_manifold(s, precise=True) for s in solids], m3d.OpType.Add)
    a = np.asarray(channel["start"])
    w = np.asarray(channel["axis"])
    rays = [union.ray_cast(a + 1e-6 * reach * w, a + reach * w)]
    return not any(rays) and union.winding_number([a + reach * w])[0] == 0


def test_a_sphere_gets_one_sprue_and_no_vent(tmp_path):
    """Radius 20 mm: one maximum whatever the orientation, so one sprue and no
    vent. From the files: the sprue opens the cavity to the outside (the
    pieces alone enclose no cavity any more), and the verdict, which plugs it,
    still finds a mold whose cavity is the cast."""
    m = trimesh.creation.icosphere(3, radius=20.0)
    mesh = clean_mesh(np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64))
    out = tmp_path / "out"
    res = run_pipeline(mesh, JobParams(), str(out))
    rep = json.loads((out / "report.json").read_text())
    assert rep["verdict"]["manufacturable"] is True, rep["verdict"]["reasons"]
    ch = rep["channels"]
    assert ch["cut"] and [c["kind"] for c in ch["channels"]] == ["sprue"] and ch["air_traps"] == 0
    sprue = ch["channels"][0]
    assert sprue["diameter"] == pytest.approx(6.0) and sprue["pieces"]
    solids = written_pieces(out)
    assert _open_to_the_outside(solids, sprue, reach=100.0)
    cast = trimesh.load(out / "deformed.ply", process=False)
    sealed_before = cavity_check([to_manifold(Solid(p.V, p.F)) for p in res.pieces.solids], cast.volume)
    assert sealed_before["cavity_volume"] < 1e-3 * cast.volume  # the sprue leaks, as it should
    manifest = json.loads((out / "mill" / "manifest.json").read_text())
    assert {p["piece"] for p in manifest["pieces"] if p["features"]} == set(sprue["pieces"])
    assert (out / "assembly_pour.3mf").exists()


def _towers():
    """A bar 120 x 40 x 20 mm with a tower 40 mm high at one end and one 24 mm
    high at the other: poured upright, the lower tower traps air."""
    base = trimesh.creation.box((60.0, 20.0, 10.0))
    a = trimesh.creation.box((14.0, 20.0, 20.0))
    a.apply_translation([-23.0, 0.0, 15.0])
    b = trimesh.creation.box((14.0, 20.0, 12.0))
    b.apply_translation([23.0, 0.0, 11.0])
    u = trimesh.boolean.union([base, a, b], engine="manifold")
    u.merge_vertices()
    u.apply_scale(2.0)
    u = u.subdivide_to_size(8.0)
    return clean_mesh(np.asarray(u.vertices), np.asarray(u.faces, dtype=np.int64))


@pytest.mark.slow
def test_the_lower_tower_gets_a_vent_that_reaches_the_outside(tmp_path):
    """Poured upright (+z), the sprue enters the higher tower's top and the lower
    tower's top gets a vent; both run clear out of the mold through the pieces as
    written, every piece still comes out (the cuts only take material away), and
    with the channels plugged the cavity is the cast."""
    mesh = _towers()
    out = tmp_path / "out"
    run_pipeline(mesh, JobParams(pour_direction=(0.0, 0.0, 1.0)), str(out))
    rep = json.loads((out / "report.json").read_text())
    assert rep["verdict"]["manufacturable"] is True, rep["verdict"]["reasons"]
    ch = rep["channels"]
    kinds = sorted(c["kind"] for c in ch["channels"])
    assert kinds == ["sprue", "vent"] and ch["pour_direction"] == [0.0, 0.0, 1.0]
    sprue = next(c for c in ch["channels"] if c["kind"] == "sprue")
    vent = next(c for c in ch["channels"] if c["kind"] == "vent")
    assert sprue["start"][2] == pytest.approx(50.0) and sprue["start"][0] < -30
    assert vent["start"][2] == pytest.approx(34.0) and vent["start"][0] > 30
    assert vent["diameter"] == pytest.approx(1.5)
    solids = written_pieces(out)
    for c in (sprue, vent):
        assert _open_to_the_outside(solids, c, reach=200.0)
    assert rep["mold"]["all_removable"] is True
    cast = trimesh.load(out / "deformed.ply", process=False)
    assert rep["verdict"]["measured"]["pieces"]["cavity"]["cast_volume"] == pytest.approx(
        signed_volume(np.asarray(cast.vertices), np.asarray(cast.faces, dtype=np.int64)), rel=1e-6)


def test_channels_are_skipped_on_a_cast_too_small_for_them(tmp_path):
    """A sphere 16 mm across with a 6 mm sprue: skipped, and the report says why."""
    m = trimesh.creation.icosphere(2, radius=8.0)
    mesh = clean_mesh(np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64))
    rep = run_pipeline(mesh, JobParams(), str(tmp_path / "out")).report
    assert rep["channels"]["cut"] is False and "6 mm sprue" in rep["channels"]["skipped"]
    assert any("6 mm sprue" in w for w in rep["warnings"])
    assert rep["fasteners"]["made"] is False and "16 mm flange" in rep["fasteners"]["skipped"]
    assert rep["verdict"]["manufacturable"] is True


@pytest.mark.parametrize("bad", [{"pour_direction": (0.0, 0.0, 0.0)}, {"funnel_diameter": 4.0},
                                 {"vent_diameter": float("nan")}, {"sprue_diameter": -1.0}])
def test_bad_channel_parameters_are_refused(bad):
    with pytest.raises(ValueError):
        JobParams(**bad)


def test_shrinkage_scales_the_cavity_and_not_the_cast(tmp_path):
    """shrinkage 2%: the pieces as written enclose a void 1.02^3 times the cast's
    volume (channels off, so the mold is sealed), while the cast itself, the one
    compared with the input, keeps its size."""
    import manifold3d as m3d

    from mold.pieces import shell_volumes

    m = trimesh.creation.icosphere(3, radius=20.0)
    mesh = clean_mesh(np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64))
    out = tmp_path / "out"
    rep = run_pipeline(mesh, JobParams(shrinkage=2.0, channels=False), str(out)).report
    assert rep["verdict"]["manufacturable"] is True, rep["verdict"]["reasons"]
    union = m3d.Manifold.batch_boolean([to_manifold(s, precise=True) for s in written_pieces(out)], m3d.OpType.Add)
    U = union.to_mesh64()
    voids = [-v for v in shell_volumes(np.asarray(U.vert_properties)[:, :3], np.asarray(U.tri_verts, dtype=np.int64))
             if v < 0]
    cast = trimesh.load(out / "deformed.ply", process=False)
    assert max(voids) == pytest.approx(1.02**3 * cast.volume, rel=1e-4)
    assert np.ptp(cast.vertices, axis=0).max() == pytest.approx(40.0, rel=1e-3)
    assert rep["mold"]["cavity_scale"] == pytest.approx(1.02)


def test_a_coarse_proxy_keeps_the_persistent_maxima():
    """Large casts compare orientations on vertices clustered into cells: the
    two bumps' maxima persist on the proxy (same count, same places) and the
    noise's do not, while the mesh itself has dozens of noisy maxima."""
    from mold.pour import proxy

    V, F = _two_bumps(noise=2e-3)
    cluster, E = proxy(V, F, cell=0.03)
    k = int(cluster.max()) + 1
    assert k < len(V) / 3
    P = np.zeros((k, 3))
    np.add.at(P, cluster, V)
    P /= np.bincount(cluster)[:, None]
    up = np.array([0.0, 0.0, 1.0])
    coarse = persistent_maxima(P, np.column_stack([E, E[:, 1]]), up, min_persistence=0.05)
    fine = persistent_maxima(V, F, up, min_persistence=0.05)
    assert len(coarse.tops) == len(fine.tops) == 1 and len(coarse.vents) == len(fine.vents) == 1
    assert np.allclose(P[coarse.vents[0], :2], V[fine.vents[0], :2], atol=0.03)
    assert len(persistent_maxima(V, F, up, min_persistence=0.0).vents) > 30


def test_an_open_cast_gets_no_channels_and_says_why(tmp_path):
    """A sphere 40 mm across with a hole: nothing to fill, so no channels, a
    warning, and no traceback (manifold3d refuses an open cast)."""
    m = trimesh.creation.icosphere(3, radius=20.0)
    keep = m.triangles_center[:, 2] < 18.0
    mesh = clean_mesh(np.asarray(m.vertices), np.asarray(m.faces[keep], dtype=np.int64))
    rep = run_pipeline(mesh, JobParams(), str(tmp_path / "out")).report
    assert rep["channels"]["cut"] is False and "not a closed surface" in rep["channels"]["skipped"]
    assert any("not a closed surface" in w for w in rep["warnings"])
    assert rep["fasteners"]["made"] is False and "not a closed surface" in rep["fasteners"]["skipped"]
