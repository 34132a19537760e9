"""Exports: the 3MF declares the input's unit, so a slicer reads the true size."""

import numpy as np
import pytest
import trimesh

from pipeline.export import set_3mf_unit


@pytest.mark.parametrize(("unit", "name"), [("mm", "millimeter"), ("in", "inch"), ("cm", "centimeter"), ("m", "meter")])
def test_3mf_unit_is_the_input_unit(tmp_path, unit, name):
    path = str(tmp_path / "a.3mf")
    box = trimesh.creation.box(extents=[2.0, 3.0, 4.0])
    trimesh.Scene([box]).export(path)
    set_3mf_unit(path, unit)
    loaded = trimesh.load(path)
    assert loaded.units.startswith(name)  # trimesh reads the model's unit attribute
    geom = next(iter(loaded.geometry.values())) if hasattr(loaded, "geometry") else loaded
    np.testing.assert_allclose(np.ptp(geom.vertices, axis=0), [2.0, 3.0, 4.0])  # coordinates untouched
