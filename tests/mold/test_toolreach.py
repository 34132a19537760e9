"""Tool reach of a milled part (mold.toolreach) on shapes with known answers."""

import numpy as np
import pytest
from helpers.meshes import height_grid

from mold.toolreach import tool_reach


def test_a_circular_trough_has_its_radius_and_its_steepest_wall():
    R = 0.6  # the lower arc of a circle of radius R around (0.5, z = 1): a valley of radius R everywhere
    V, F = height_grid(120, lambda x, y: 1.0 - np.sqrt(R**2 - (x - 0.5) ** 2))
    reach = tool_reach(V, F)
    assert reach.min_concave_radius == pytest.approx(R, rel=0.02)
    assert reach.steepest_wall_deg == pytest.approx(np.degrees(np.arcsin(0.5 / R)), abs=1.0)  # a secant
    bump, Fb = height_grid(120, lambda x, y: np.sqrt(R**2 - (x - 0.5) ** 2))  # convex: nothing concave
    assert tool_reach(bump, Fb).min_concave_radius is None


def test_a_ramp_its_depth_and_the_material_under_the_cut():
    V, F = height_grid(20, lambda x, y: 0.2 + 0.5 * x)
    r = tool_reach(V, F)
    assert r.min_concave_radius is None
    assert r.steepest_wall_deg == pytest.approx(np.degrees(np.arctan(0.5)), abs=1e-6)
    assert r.cut_depth == pytest.approx(0.5) and r.base_thickness == pytest.approx(0.0)
    below = np.vstack([V, [[0.0, 0.0, 0.0]]])  # a stock corner 0.2 below the lowest cut
    assert tool_reach(below, F).base_thickness == pytest.approx(0.2)


def test_a_v_groove_is_a_sharp_inside_corner():
    V, F = height_grid(21, lambda x, y: 0.2 + np.abs(x - 0.5))  # a 90 degree V along y
    r = tool_reach(V, F)
    assert r.min_concave_radius == 0.0 and r.sharp_concave_edges >= 20
