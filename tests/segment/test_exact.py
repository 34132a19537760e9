"""Exact MILP minimum of the segmentation energy: matches hand-computed optima and
bounds alpha-expansion from below."""

import numpy as np
import pytest
import trimesh

from segment.directions import DirectionOptions
from segment.energy import EnergyOptions, SegmentationProblem
from segment.exact import exact_minimum
from segment.expansion import ExpansionOptions, minimize
from segment.facesets import FaceSetOptions, compute_face_sets
from segment.geometry import face_graph


def _problem(V, F, budget, label_cost=1000.0, kind="height_field"):
    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=budget), workers=1),
                           rng=np.random.default_rng(0))
    return SegmentationProblem(V, F, face_graph(F), fs, EnergyOptions(label_cost=label_cost, kind=kind))


def test_cube_optimum_is_two_corner_pieces():
    m = trimesh.creation.box((1, 1, 1))
    V, F = np.asarray(m.vertices) + 0.5, np.asarray(m.faces, dtype=np.int64)
    p = _problem(V, F, 100)
    ex = exact_minimum(p, time_limit=60)
    assert ex.optimal
    # two pieces, three cube faces each, cut along the six cube edges of a skew hexagon
    assert ex.energy == pytest.approx(6.0 + 2 * 1000.0, rel=1e-9)
    en = p.energy(ex.labels)
    assert en.hard_violations == 0 and len(np.unique(ex.labels)) == 2
    assert ex.lower_bound <= ex.energy + 1e-6


@pytest.mark.slow  # 12-18 s
def test_expansion_never_beats_the_exact_minimum():
    s = trimesh.creation.icosphere(1)
    V, F = (np.asarray(s.vertices) + 1) / 2, np.asarray(s.faces, dtype=np.int64)
    p = _problem(V, F, 12, label_cost=0.5)
    ex = exact_minimum(p, time_limit=120)
    assert ex.optimal and ex.energy is not None
    assert ex.lower_bound == pytest.approx(ex.energy, rel=1e-6)
    res = minimize(p, ExpansionOptions(restarts=2, workers=1, seed=0, strategy="flat"))
    e = res.best.energy
    assert e.hard_violations == 0
    assert e.seam + e.label_cost >= ex.energy - 1e-9
    print(f"icosphere(1), 12 directions, lambda 0.5: expansion {e.seam + e.label_cost:.4f}, exact {ex.energy:.4f}")
    # the MILP's labeling, evaluated by the energy code, is what the MILP reports
    en = p.energy(ex.labels)
    assert en.hard_violations == 0 and en.seam + en.label_cost == pytest.approx(ex.energy)


def test_print_mode_refused():
    s = trimesh.creation.icosphere(1)
    V, F = (np.asarray(s.vertices) + 1) / 2, np.asarray(s.faces, dtype=np.int64)
    with pytest.raises(ValueError, match="print"):
        exact_minimum(_problem(V, F, 12, kind="overhang"))


def test_lexicographic_equals_strict_when_feasible():
    m = trimesh.creation.box((1, 1, 1))
    V, F = np.asarray(m.vertices) + 0.5, np.asarray(m.faces, dtype=np.int64)
    p = _problem(V, F, 60)
    strict = exact_minimum(p, time_limit=60)
    lex = exact_minimum(p, time_limit=60, hard="lexicographic")
    assert lex.optimal and lex.hard_violations == 0
    assert lex.energy == pytest.approx(strict.energy)
