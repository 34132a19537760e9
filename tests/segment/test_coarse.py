"""The coarse cluster level (segment.coarse) and the face-set transpose."""

import numpy as np
from helpers.meshes import data_path

from segment.directions import DirectionOptions
from segment.energy import EnergyOptions, SegmentationProblem
from segment.expansion import greedy_labels, run_expansion
from segment.facesets import FaceSetOptions, compute_face_sets
from segment.geometry import face_graph


def test_coarse_energy_is_fine_energy_and_clusters_valid():
    from pipeline.meshio import load_mesh
    from segment.coarse import CoarseProblem, cluster_faces

    m = load_mesh(data_path("spot.obj"))
    V, F = m.V_unit, m.F
    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=40)))
    p = SegmentationProblem(V, F, face_graph(F), fs, EnergyOptions())
    cl = cluster_faces(p, size=32)
    assert 0 < cl.n < p.m and np.bincount(cl.of_face).max() <= 32
    cp = CoarseProblem(p, cl)
    # every cluster may take every label of its set, and only labels all its faces may take
    for lab in range(0, p.L, max(1, p.L // 25)):
        clusters = cp.facesets.faces_of(lab)
        faces = np.flatnonzero(np.isin(cl.of_face, clusters))
        assert np.isin(faces, fs.faces_of(lab)).all()
    rng = np.random.default_rng(2)
    init = greedy_labels(cp, rng, 0.3)
    r = run_expansion(cp, init, rng, max_sweeps=3)
    fine = cp.expand(r.labels)
    assert p.energy(fine) == r.energy  # coarse energies are exact fine energies


def test_transpose_matches_sorted_pairs():
    """The blocked counting-sort transpose equals sorting the (face, label)
    pairs, with marks carried along."""
    from segment.energy import transpose_sets

    rng = np.random.default_rng(5)
    m, L = 5000, 37
    rows = [np.sort(rng.choice(m, size=rng.integers(0, m), replace=False)) for _ in range(L)]
    indptr = np.r_[0, np.cumsum([len(r) for r in rows])].astype(np.int64)
    members = np.concatenate(rows).astype(np.int64)
    marked = rng.random(len(members)) < 0.3
    lab_of = np.repeat(np.arange(L), np.diff(indptr))
    order = np.lexsort((lab_of, members))
    for workers in (1, 2, 3, 7):  # threads over face ranges of equal nnz
        fptr, labs, mk = transpose_sets(indptr, members, marked, m, workers)
        np.testing.assert_array_equal(fptr, np.r_[0, np.cumsum(np.bincount(members, minlength=m))])
        np.testing.assert_array_equal(labs, lab_of[order])
        np.testing.assert_array_equal(mk, marked[order])
