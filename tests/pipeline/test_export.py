"""Exports: the 3MF declares the input's unit, so a slicer reads the true size."""

import numpy as np
import pytest
import trimesh

from pipeline.export import write_3mf


@pytest.mark.parametrize(("unit", "name"), [("mm", "millimeter"), ("in", "inch"), ("cm", "centimeter"), ("m", "meter")])
def test_3mf_unit_is_the_input_unit(tmp_path, unit, name):
    path = str(tmp_path / "a.3mf")
    box = trimesh.creation.box(extents=[2.0, 3.0, 4.0])
    write_3mf(path, trimesh.Scene([box]), unit)
    loaded = trimesh.load(path)
    assert loaded.units.startswith(name)  # trimesh reads the model's unit attribute
    geom = next(iter(loaded.geometry.values())) if hasattr(loaded, "geometry") else loaded
    np.testing.assert_allclose(np.ptp(geom.vertices, axis=0), [2.0, 3.0, 4.0])  # coordinates untouched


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
