"""The contact-width search (mold.assembly): trying widths in forked workers
gives the same pieces as trying them one after the other."""

import numpy as np
import pytest
from helpers.molds import stacked_spheres

from mold.assembly import AssemblyOptions, build_assembly


@pytest.mark.parametrize("workers", [2, 3])
def test_widths_tried_in_workers_give_the_same_assembly(workers):
    # one mold whose pieces run into the other sphere: no width passes, all four are tried
    V, F, seg, D = stacked_spheres(1.95, shift_x=1.0)
    one = build_assembly(V, F, seg, D, AssemblyOptions("mold", wall=1.0), cast_closed=True)
    par = build_assembly(V, F, seg, D, AssemblyOptions("mold", wall=1.0, workers=workers), cast_closed=True)
    assert len(one.tried) == 4 and par.tried == one.tried
    assert par.width == one.width and par.overlaps == one.overlaps and par.removal == one.removal
    assert par.manifold_status == one.manifold_status and par.cast_overlap == one.cast_overlap
    for a, b in zip(one.solids, par.solids, strict=True):
        np.testing.assert_array_equal(a.V, b.V)
        np.testing.assert_array_equal(a.F, b.F)


def test_the_search_stops_at_the_first_width_that_passes_in_workers_too():
    V, F, seg, D = stacked_spheres(2.6)  # two molds that come apart at the widest walls
    par = build_assembly(V, F, seg, D, AssemblyOptions("mold", wall=1.0, workers=2), cast_closed=True)
    assert len(par.tried) == 1 and not par.overlaps and all(r["removable"] for r in par.removal)
    assert par.width == par.tried[0]["width"]
