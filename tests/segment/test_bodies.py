"""Labeling several bodies one at a time (segment.bodies): the body's face sets
are exactly the whole mesh's, each body ends with its own labels, and the
result is no worse than labeling the whole mesh at once."""

import numpy as np
import trimesh

from segment.bodies import by_body_result, mesh_bodies, minimize_by_body, sub_facesets
from segment.directions import DirectionOptions
from segment.energy import EnergyOptions, SegmentationProblem
from segment.expansion import ExpansionOptions, minimize
from segment.facesets import FaceSetOptions, compute_face_sets
from segment.geometry import face_graph
from segment.segments import segment_mesh


def _three_bodies():
    parts = [trimesh.creation.icosphere(2, radius=0.15).apply_translation([0.2, 0.2, 0.2]),
             trimesh.creation.box(bounds=[[0.5, 0.1, 0.1], [0.8, 0.4, 0.3]]),
             trimesh.creation.icosphere(2, radius=0.12).apply_translation([0.3, 0.7, 0.6])]
    m = trimesh.util.concatenate(parts)
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=60)), rng=np.random.default_rng(0))
    return V, F, fs


def test_a_bodys_face_sets_are_the_whole_meshs_renumbered():
    V, F, fs = _three_bodies()
    b = mesh_bodies(face_graph(F), len(F), fs)
    assert b.count == 3
    local = np.zeros(len(F), dtype=np.int64)
    seen = 0
    for k in range(3):
        faces = np.flatnonzero(b.body == k)
        local[faces] = np.arange(len(faces))
        labels = np.flatnonzero(b.label_body == k)
        sub = sub_facesets(fs, labels, local)
        seen += len(labels)
        for i, j in enumerate(labels):
            ptr, sp = slice(fs.members_indptr[j], fs.members_indptr[j + 1]), slice(*sub.members_indptr[i:i + 2])
            assert np.array_equal(faces[sub.faces_of(i)], fs.faces_of(j))  # same faces, same order
            assert np.array_equal(sub.marked[sp], fs.marked[ptr]) and np.array_equal(sub.flipped[sp], fs.flipped[ptr])
            assert np.allclose(sub.label_directions[i], fs.label_directions[j])
    assert seen == int((np.diff(fs.members_indptr) > 0).sum())  # every face set lies on one body


def test_bodies_labelled_alone_are_no_worse_than_together():
    V, F, fs = _three_bodies()
    energy, expansion = EnergyOptions(label_cost=1000.0), ExpansionOptions(restarts=2, workers=1, seed=0)
    g = face_graph(F)
    b = mesh_bodies(g, len(F), fs)
    problem = SegmentationProblem(V, F, g, fs, energy)
    res = by_body_result(problem, minimize_by_body(V, F, g, fs, b, energy, expansion))
    labels = res.best.labels
    assert (b.label_body[labels] == b.body).all()  # every face labelled from its own body
    assert res.best.energy.hard_violations == 0
    whole = minimize(problem, expansion).best.energy
    assert res.best.energy.key() <= whole.key()
    assert res.best.restart == -1
    assert all(res.best.energy.key() <= r.energy.key() for r in res.runs)


def test_small_bodies_are_labelled_in_groups():
    V, F, fs = _three_bodies()
    g = face_graph(F)
    sizes = np.bincount(mesh_bodies(g, len(F), fs).body)
    grouped = mesh_bodies(g, len(F), fs, min_faces=int(sizes[0]) + 1)  # the first body joins the second
    assert grouped.count == 2
    assert np.bincount(grouped.body).tolist() == [sizes[0] + sizes[1], sizes[2]]
    assert mesh_bodies(g, len(F), fs, min_faces=10**6).count == 1
    # segment_mesh groups these small bodies into one problem
    seg = segment_mesh(V, F, fs, EnergyOptions(label_cost=1000.0), ExpansionOptions(restarts=2, workers=1))
    assert seg.expansion.best.restart >= 0 and seg.violations.count == 0


def test_a_bodys_edge_weights_are_the_whole_graphs():
    from segment.bodies import _edge_keys, _edge_weight

    V, F, fs = _three_bodies()
    g = face_graph(F)
    m = len(F)
    w = np.random.default_rng(1).uniform(0.5, 2.0, len(g.dual_i))
    by_pair = {(min(a, b), max(a, b)): x for a, b, x in zip(g.dual_i.tolist(), g.dual_j.tolist(), w, strict=True)}
    keys = _edge_keys(g.dual_i, g.dual_j, m)
    order = np.argsort(keys)
    b = mesh_bodies(g, m, fs)
    for k in range(b.count):
        faces = np.flatnonzero(b.body == k)
        sub = face_graph(F[faces])
        got = _edge_weight(keys[order], w[order], sub, faces, m)
        want = [by_pair[(min(x, y), max(x, y))] for x, y in zip(faces[sub.dual_i], faces[sub.dual_j], strict=True)]
        assert np.array_equal(got, want)
