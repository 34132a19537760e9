"""Units and sizes: an implausible size is reported, target_size scales the cast."""

import numpy as np
import trimesh
from helpers.meshes import data_path

from pipeline.meshio import load_mesh
from pipeline.params import JobParams
from pipeline.run import run_pipeline

FAST = {"directions": 20, "restarts": 1}


def test_a_unit_scale_model_in_mm_is_flagged_and_target_size_scales_it(tmp_path):
    mesh = load_mesh(data_path("spot.obj"))  # about 1.7 units long: 1.7 mm as mm
    small = run_pipeline(mesh, JobParams(**FAST), str(tmp_path / "a"), until="facesets").report
    assert len(small["warnings"]) == 1 and "smaller than a cast usually is" in small["warnings"][0]
    assert small["scale"]["factor"] == 1.0
    ok = run_pipeline(mesh, JobParams(**FAST, unit="m"), str(tmp_path / "b"), until="facesets").report
    assert ok["warnings"] == []  # 1.7 m is a plausible cast
    big = run_pipeline(mesh, JobParams(**FAST, target_size=150.0), str(tmp_path / "c"), until="facesets").report
    assert big["warnings"] == [] and abs(big["scale"]["longest_side"] - 150.0) < 1e-9
    out = trimesh.load(tmp_path / "c" / "mesh.ply", process=False)
    assert abs(float(np.ptp(out.vertices, axis=0).max()) - 150.0) < 1e-4
    assert abs(big["scale"]["factor"] - 150.0 / float(np.ptp(mesh.V, axis=0).max())) < 1e-12


def test_target_size_leaves_the_unit_cube_stages_exactly_as_they_were(tmp_path):
    """The segmentation can change with a rounding error in the unit-cube
    vertices, so a scaled copy keeps its original's exactly: same unit-cube
    vertices, same labeling."""
    mesh = load_mesh(data_path("spot.obj"))
    a = run_pipeline(mesh, JobParams(**FAST), str(tmp_path / "a"), until="segment")
    b = run_pipeline(mesh, JobParams(**FAST, target_size=123.456), str(tmp_path / "b"), until="segment")
    np.testing.assert_array_equal(a.mesh.V_unit, b.mesh.V_unit)
    np.testing.assert_array_equal(a.segmentation.segmentation.labels, b.segmentation.segmentation.labels)
    assert abs(float(np.ptp(b.mesh.V, axis=0).max()) - 123.456) < 1e-9
