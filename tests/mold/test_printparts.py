"""Print mode (Sec. 8.5): overhang face sets, Eq. 18 seams, parts closed by planar bases."""

import numpy as np
import pytest
import trimesh
from helpers.meshes import data_path

from mold.printparts import boundary_loops, overhang_area, print_part
from pipeline.meshio import load_mesh
from pipeline.params import JobParams
from pipeline.run import run_pipeline
from segment.directions import DirectionOptions
from segment.facesets import FaceSetOptions, compute_face_sets
from segment.geometry import face_normals_areas


def test_hemisphere_closed_by_a_planar_disc():
    s = trimesh.intersections.slice_mesh_plane(trimesh.creation.icosphere(3), [0, 0, 1.0], [0, 0, 0])
    s.merge_vertices()
    V, upper = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)  # open dome, rim exactly at z = 0
    loops = boundary_loops(upper)
    assert len(loops) == 1 and np.allclose(V[loops[0], 2], 0.0)
    # +z: the disc lies on the build plate; -z: the part stands on its apex
    part = print_part(V, upper, np.array([0.0, 0, -1.0]), np.cos(np.radians(45)), 1e-3)
    up = print_part(V, upper, np.array([0.0, 0, 1.0]), np.cos(np.radians(45)), 1e-3)
    assert up.watertight and up.base_loops == 1
    m = trimesh.Trimesh(up.V, up.F, process=False)
    assert m.is_watertight and m.volume > 0
    # closed by the equatorial disc: the inscribed polyhedral hemisphere's volume
    assert 0.97 * (2 / 3) * np.pi < m.volume < (2 / 3) * np.pi
    # with the disc on the plate nothing needs support; upside down the disc overhangs fully
    assert up.overhang_area == 0.0
    # standing on its apex, the dome's cap within 45 degrees of the apex overhangs: 2 pi (1 - cos 45)
    assert part.overhang_area == pytest.approx(2 * np.pi * (1 - np.cos(np.radians(45))), rel=0.05)


def test_a_bowl_capped_at_its_rim_is_inside_out_and_the_verdict_says_so():
    """A dome's inner face (normals towards the centre, as a bowl's inside) closes
    around the outside: negative volume. The half-edge test alone calls it
    watertight; the verdict must not."""
    from types import SimpleNamespace

    from pipeline.stages import run_certify

    s = trimesh.intersections.slice_mesh_plane(trimesh.creation.icosphere(3), [0, 0, 1.0], [0, 0, 0])
    s.merge_vertices()
    V, dome = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    cos45 = np.cos(np.radians(45))
    good = print_part(V, dome, np.array([0.0, 0, 1.0]), cos45, 1e-3)
    bowl = print_part(V, dome[:, ::-1], np.array([0.0, 0, -1.0]), cos45, 1e-3)
    assert good.watertight and good.volume == pytest.approx(trimesh.Trimesh(good.V, good.F).volume)
    assert bowl.watertight and bowl.volume == pytest.approx(-good.volume)
    verdict = run_certify(None, None, None, None, SimpleNamespace(parts=[good, bowl]), None, 1.0)
    assert verdict.manufacturable is False
    assert [(r.check, r.where["piece"]) for r in verdict.reasons] == [("volume", 1)]
    assert "inside out" in verdict.reasons[0].detail


def test_overhang_face_sets_follow_eq17():
    s = trimesh.creation.icosphere(2)
    V, F = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    d = np.array([0.0, 0.0, 1.0])
    fs = compute_face_sets(
        V,
        F,
        FaceSetOptions(kind="overhang", overhang_angle=30, sampling=DirectionOptions(budget=6)),
        fixed_directions=d[None],
    )
    N, _ = face_normals_areas(V, F)
    members = fs.faces_of(0)
    expect = np.flatnonzero(N @ d >= -np.cos(np.radians(30)))
    np.testing.assert_array_equal(members, expect)
    assert not fs.marked.any()


@pytest.mark.slow
def test_print_mode_on_bunny(tmp_path):
    mesh = load_mesh(data_path("stanford-bunny.obj"))
    common = {"directions": 100, "restarts": 2}
    pr = run_pipeline(mesh, JobParams(**common, mode="print"), str(tmp_path / "print"), until="mold")
    mo = run_pipeline(mesh, JobParams(**common, mode="mold"), str(tmp_path / "mold"), until="segment")
    rep = pr.report["print"]
    print(
        "pieces: print",
        pr.report["pieces"],
        "mold",
        mo.report["pieces"],
        "| part overhang",
        [round(p["overhang_area"], 6) for p in rep["parts"]],
        "best single",
        rep["best_single_orientation"],
    )
    assert pr.report["pieces"] < mo.report["pieces"]
    best = rep["best_single_orientation"]["overhang_area"]
    assert best > 0
    for p in rep["parts"]:
        assert p["overhang_area"] < best
        assert (tmp_path / "print" / p["file"]).exists()
    watertight = [p["watertight"] for p in rep["parts"]]
    assert sum(watertight) >= len(watertight) - 1, watertight


def test_overhang_measure_ignores_the_plate():
    box = trimesh.creation.box()
    V, F = np.asarray(box.vertices), np.asarray(box.faces, dtype=np.int64)
    assert overhang_area(V, F, np.array([0, 0, 1.0]), np.cos(np.radians(45)), 1e-6) == 0.0
    # tilted by 60 degrees the bottom face is no longer on the plate... only its lowest edge is
    R = trimesh.transformations.rotation_matrix(np.radians(60), [1, 0, 0])[:3, :3]
    a = overhang_area(V @ R.T, F, np.array([0, 0, 1.0]), np.cos(np.radians(45)), 1e-6)
    assert a == pytest.approx(1.0)  # one unit face overhangs (60 > 45 degrees), the other down face is at 30
