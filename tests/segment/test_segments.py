"""Segmentation end to end: labels split into segments (Sec. 5), on known shapes."""

import numpy as np
import pytest
import trimesh
from helpers.meshes import data_path, unit
from helpers.segmentation import assert_valid, segment_with

from segment.directions import DirectionOptions
from segment.energy import EnergyOptions, SegmentationProblem
from segment.expansion import ExpansionOptions
from segment.facesets import FaceSetOptions, compute_face_sets
from segment.geometry import face_graph
from segment.segments import segment_mesh


def test_sphere_two_pieces(sphere):
    V, F = sphere
    fs, seg = segment_with(V, F)
    assert seg.n_segments == 2
    assert seg.violations.count == 0
    d0, d1 = seg.segment_directions
    assert d0 @ d1 == pytest.approx(-1.0)
    assert seg.seg_flipped.sum() == 0
    assert_valid(F, fs, seg)


def test_cube_two_corner_pieces():
    m = trimesh.creation.box((1, 1, 1))
    V, F = np.asarray(m.vertices) + 0.5, np.asarray(m.faces, dtype=np.int64)
    fs, seg = segment_with(V, F, budget=100)
    assert seg.n_segments == 2 and seg.violations.count == 0
    N = np.asarray(m.face_normals)
    for s in range(2):
        d = seg.segment_directions[s]
        normals = np.unique(np.round(N[seg.segment_of_face == s]), axis=0)
        assert len(normals) == 3  # three cube faces per piece ...
        assert np.all(normals @ d > 0)  # ... all seen from a corner direction
        assert np.all(np.abs(d) > 0.05)  # strictly inside an octant
    assert seg.segment_directions[0] @ seg.segment_directions[1] < -0.99
    # the seam is the skew hexagon of 6 cube edges of length 1 (in the unit cube)
    assert seg.energy.seam == pytest.approx(6.0)


def _pocket_block():
    """Unit block with a blind square pocket in the top face (depth 0.5)."""
    outer = trimesh.creation.box((1, 1, 1))
    pocket = trimesh.creation.box((0.4, 0.4, 0.5))
    pocket.apply_translation((0, 0, 0.25 + 1e-9))
    m = outer.difference(pocket, engine="manifold")
    V, F = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=0.08)
    return unit(V), np.asarray(F, dtype=np.int64)


def test_pocket_block_needs_a_core():
    """Lower bound 3, by hand. At gamma 0 a face with normal n may take a label
    only if d . n >= 0. The outer box has normals +-x, +-y, +-z and the sampled
    directions are generic (no zero component), so two labels d1, d2 can cover
    all faces only if they lie in opposite octants. Say d1_z > 0: the top face
    and the pocket floor (+z) take d1. The pocket wall facing -x then needs a
    label with d_x < 0; if d1_x > 0 that is d2 (d2_z < 0). At the wall/floor
    seam the floor's outward tangent is +x and the wall's is -z, so Eq. 4 asks
    d2 . (+x) >= 0, which fails. The same holds for the wall facing -y or +x,
    whichever disagrees with d1: two pieces are impossible, three needed (a
    core for the pocket). Known gap: the optimizer does not always find a
    labeling without violations here; when it leaves some they are reported
    (counted and located), which this test checks too."""
    V, F = _pocket_block()
    fs, seg = segment_with(V, F, budget=120, gamma=0.0, restarts=3, lam=1e6)
    print("pocket block pieces:", seg.n_segments, "violations:", seg.violations.count)
    assert seg.n_segments >= 3
    assert seg.seg_flipped.sum() == 0  # gamma 0: no relaxation, no flipped faces
    assert seg.violations.count == seg.energy.hard_violations
    assert_valid(F, fs, seg)
    # in mill mode (no shell constraint) the two-octant argument does not apply
    fs2, seg2 = segment_with(V, F, budget=120, gamma=0.0, restarts=2, shell="none")
    assert seg2.violations.count == seg2.energy.hard_violations


@pytest.mark.slow
def test_label_cost_reduces_pieces_on_bunny():
    from pipeline.meshio import load_mesh

    m = load_mesh(data_path("stanford-bunny.obj"))
    V, F = m.V_unit, m.F
    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=40)))
    counts = {}
    for lam in (0.0, 1000.0):
        seg = segment_mesh(
            V, F, fs, EnergyOptions(label_cost=lam), ExpansionOptions(restarts=1, max_sweeps=4, workers=1)
        )
        counts[lam] = seg.n_segments
    print("bunny pieces: lambda 0 ->", counts[0.0], ", lambda 1000 ->", counts[1000.0])
    assert counts[0.0] > counts[1000.0]


def test_same_seed_same_result_and_energy_recomputes():
    from pipeline.meshio import load_mesh

    m = load_mesh(data_path("spot.obj"))
    V, F = m.V_unit, m.F
    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=40)), rng=np.random.default_rng(5))
    a = segment_mesh(V, F, fs, EnergyOptions(), ExpansionOptions(restarts=2, workers=2, seed=5, max_sweeps=3))
    b = segment_mesh(V, F, fs, EnergyOptions(), ExpansionOptions(restarts=2, workers=2, seed=5, max_sweeps=3))
    np.testing.assert_array_equal(a.labels, b.labels)
    p = SegmentationProblem(V, F, face_graph(F), fs, EnergyOptions())
    fresh = p.energy(a.labels)
    assert fresh.key() == pytest.approx(a.energy.key())
    run = a.expansion.best
    assert fresh.key()[0] == run.energy.key()[0]
    assert fresh.key()[1] == pytest.approx(run.energy.key()[1], rel=1e-9)
    assert_valid(F, fs, a)
    assert a.violations.count == a.energy.hard_violations


def test_grow_rings_is_the_graph_distance():
    """On a path graph 0-1-...-29 seeded at 3 and 20, ``rings`` rings reach the
    nodes within that many steps, by ring passes (few rings) and by the
    breadth-first search (many); a mask never shrinks."""
    from segment.geometry import BFS_RINGS, grow_rings

    i, j = np.arange(29), np.arange(1, 30)
    seed = np.zeros(30, dtype=bool)
    seed[[3, 20]] = True
    dist = np.minimum(np.abs(np.arange(30) - 3), np.abs(np.arange(30) - 20))
    for rings in (0, 1, BFS_RINGS, BFS_RINGS + 1, 12, 40):
        np.testing.assert_array_equal(grow_rings(seed, j, i, rings), dist <= rings)
