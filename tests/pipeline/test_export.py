"""Exports: the 3MF declares the input's unit, so a slicer reads the true size;
several bodies give one 3MF per mold with its own pieces and cast."""

import numpy as np
import pytest
import trimesh

from pipeline.meshio import clean_mesh, load_mesh
from pipeline.params import JobParams
from pipeline.run import run_pipeline
from pipeline.threemf import BLOCK, Item3mf, Object3mf, write_3mf


def _box_object(name: str = "box") -> Object3mf:
    box = trimesh.creation.box(extents=[2.0, 3.0, 4.0])
    return Object3mf(name, np.asarray(box.vertices), np.asarray(box.faces, dtype=np.int64))


@pytest.mark.parametrize(("unit", "name"), [("mm", "millimeter"), ("in", "inch"), ("cm", "centimeter"), ("m", "meter")])
def test_3mf_unit_is_the_input_unit(tmp_path, unit, name):
    path = str(tmp_path / "a.3mf")
    write_3mf(path, [_box_object()], [Item3mf(0, "box", np.eye(4))], unit)
    loaded = trimesh.load(path)
    assert loaded.units.startswith(name)  # trimesh reads the model's unit attribute
    geom = next(iter(loaded.geometry.values())) if hasattr(loaded, "geometry") else loaded
    np.testing.assert_allclose(np.ptp(geom.vertices, axis=0), [2.0, 3.0, 4.0])  # coordinates untouched


def test_3mf_round_trips_meshes_larger_than_a_block_and_their_placement(tmp_path):
    """Two objects, one spanning several formatting blocks, the other placed by a
    rotation and translation: a reader gets the float32 positions, the
    triangles and the placement back; the file's own reader accepts it."""
    sphere = trimesh.creation.icosphere(6, radius=7.0)  # 40,962 vertices, 81,920 faces
    assert len(sphere.vertices) > BLOCK and len(sphere.faces) > 2 * BLOCK
    V = (np.asarray(sphere.vertices) + [1e3, -2e-3, 0.5]).astype(np.float32).astype(np.float64)  # as pieces are
    F = np.asarray(sphere.faces, dtype=np.int64)
    T = trimesh.transformations.rotation_matrix(0.7, [1.0, 2.0, 3.0])
    T[:3, 3] = [5.0, -6.0, 7.0]
    path = str(tmp_path / "b.3mf")
    write_3mf(path, [Object3mf("sphere", V, F), _box_object()],
              [Item3mf(0, "sphere", np.eye(4)), Item3mf(1, "placed box", T)], "mm")
    scene = trimesh.load(path, process=False)
    sph = next(g for k, g in scene.geometry.items() if "sphere" in k)
    np.testing.assert_array_equal(np.asarray(sph.vertices, dtype=np.float32), V.astype(np.float32))  # exactly
    np.testing.assert_array_equal(sph.faces, F)
    placed = scene.dump(concatenate=False)
    box = next(g for g in placed if len(g.faces) == 12)
    np.testing.assert_allclose(box.vertices, trimesh.transform_points(_box_object().V, T), atol=1e-9)
    assert len(load_mesh(open(path, "rb").read()).F) == len(F) + 12


def test_3mf_refuses_an_unknown_unit_or_a_dangling_item(tmp_path):
    with pytest.raises(ValueError, match="unit"):
        write_3mf(str(tmp_path / "c.3mf"), [_box_object()], [], "furlong")
    with pytest.raises(ValueError, match="object indices"):
        write_3mf(str(tmp_path / "c.3mf"), [_box_object()], [Item3mf(1, "x", np.eye(4))], "mm")
    assert not (tmp_path / "c.3mf").exists()


def test_thirty_segment_colours_stay_distinct():
    """Every pair of the first 30 segment colours differs by ΔE*ab >= 20 (the
    golden-ratio hues gave 5.9, and segments 1 and 9 looked alike)."""
    from pipeline.artifacts import _srgb_to_lab, segment_colors

    c = segment_colors(30)
    assert c.shape == (30, 3) and c.dtype == np.uint8 and len({tuple(x) for x in c}) == 30
    lab = _srgb_to_lab(c / 255.0)
    gap = np.linalg.norm(lab[:, None] - lab[None], axis=2)
    np.fill_diagonal(gap, np.inf)
    assert gap.min() >= 20.0
    assert (segment_colors(5) == c[:5]).all()  # a prefix: colours do not change with the count


def test_two_bodies_give_two_mold_files_each_with_its_pieces_and_cast(tmp_path):
    a = trimesh.creation.icosphere(2, radius=8.0)
    b = trimesh.creation.icosphere(2, radius=8.0).apply_translation([30.0, 0, 0])
    m = trimesh.util.concatenate([a, b])
    mesh = clean_mesh(np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64))
    rep = run_pipeline(mesh, JobParams(directions=40, restarts=1), str(tmp_path)).report
    assert rep["verdict"]["manufacturable"], rep["verdict"]["reasons"]
    assert rep["mold"]["molds"] == 2
    mold_of = [p["mold"] for p in rep["mold"]["pieces"]]
    names = [x["name"] for x in rep["mold"]["artifacts"]]
    assert [n for n in names if n.startswith("molds/")] == ["molds/mold_00.3mf", "molds/mold_01.3mf"]
    for g in (0, 1):
        scene = trimesh.load(str(tmp_path / "molds" / f"mold_{g:02d}.3mf"))
        pieces = sorted(k for k in scene.geometry if k.startswith("piece_"))
        assert pieces == [f"piece_{s:02d}" for s, k in enumerate(mold_of) if k == g] and pieces
        cast = scene.geometry["cast"]
        assert len(cast.faces) == len(a.faces)  # one sphere, not both
        centre = cast.vertices.mean(0)
        assert np.allclose(centre, [0, 0, 0], atol=0.5) or np.allclose(centre, [30, 0, 0], atol=0.5)
        for k in pieces:  # every piece of the mold surrounds its own sphere
            lo, hi = scene.geometry[k].bounds
            assert (lo[0] - 1e-6 <= centre[0] + 8.0) and (hi[0] + 1e-6 >= centre[0] - 8.0)
