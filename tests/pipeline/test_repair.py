"""Taking failed islands out of the face sets (pipeline.repair)."""

import numpy as np
from helpers.facesets import make_facesets
from helpers.meshes import height_grid

from pipeline.repair import islands, take_out, valid_start


def _sets():
    """Four faces, three labels. Face 1 is flipped in label 0 and 1; face 3 only in label 2."""
    fs = make_facesets([[0, 0, 1], [1, 0, 0], [0, 1, 0]], [[0, 1, 2], [1, 2, 3], [3]], n_faces=4)
    flipped = np.zeros(len(fs.members), dtype=bool)
    lab = np.repeat(np.arange(3), np.diff(fs.members_indptr))
    flipped[(fs.members == 1) & (lab < 2)] = True
    flipped[(fs.members == 3) & (lab == 2)] = True
    return type(fs)(**{**fs.__dict__, "flipped": flipped, "marked": flipped.copy()})


def _members(fs, j):
    return fs.members[fs.members_indptr[j]:fs.members_indptr[j + 1]].tolist()


def test_take_out_drops_only_flipped_memberships_and_keeps_every_face_covered():
    fs = _sets()
    out, n = take_out(fs, np.array([False, True, False, True]))
    # face 1 leaves labels 0 and 1 but then has no set left: it keeps them; face 3 keeps label 1
    assert n == 1
    assert _members(out, 0) == [0, 1, 2] and _members(out, 1) == [1, 2, 3] and _members(out, 2) == []
    same, n0 = take_out(fs, np.zeros(4, dtype=bool))
    assert n0 == 0 and same is fs


def test_valid_start_moves_only_faces_their_label_no_longer_holds():
    fs = _sets()
    out, _ = take_out(fs, np.array([False, False, False, True]))
    labels = np.array([0, 0, 1, 2])  # face 3's label 2 no longer holds it
    start = valid_start(out, labels)
    assert start[:3].tolist() == [0, 0, 1] and start[3] == 1  # the label in use that holds it, unflipped
    assert valid_start(fs, labels) is labels


def test_islands_grow_through_flipped_faces_of_the_same_label():
    V, F = height_grid(6)
    m = len(F)
    members = [list(range(m))]
    flipped_faces = {0, 25, 24}  # cell 0's two triangles (they share an edge) and a far corner
    fs = make_facesets([[0, 0, 1]], members, n_faces=m)
    flipped = np.isin(fs.members, list(flipped_faces))
    fs = type(fs)(**{**fs.__dict__, "flipped": flipped, "marked": flipped.copy()})
    labels = np.zeros(m, dtype=np.int64)
    seed = np.zeros(m, dtype=bool)
    seed[0] = True
    got = np.flatnonzero(islands(fs, F, labels, seed)).tolist()
    assert got == [0, 25]
    labels[25] = 1  # the same faces in another label are no island of label 0
    assert np.flatnonzero(islands(fs, F, labels, seed)).tolist() == [0]


def test_unreachable_takes_the_blocked_segments_faces_out_of_every_label_they_cannot_leave_by():
    """A box under a plate over its left half: the top segment (label +z) is
    blocked by the cast. Its faces under the plate leave label 0; its faces
    whose ray along label 2 (up and to the left) hits the plate leave label 2,
    so the next labeling cannot move them there either. The side segment,
    which can leave, gives nothing, and neither do other segments' faces."""
    import trimesh

    from pipeline.repair import unreachable

    box = trimesh.creation.box(bounds=[[0, 0, 0], [1, 1, 1]]).subdivide().subdivide()
    plate = trimesh.creation.box(bounds=[[-0.2, -0.2, 2.0], [0.5, 1.2, 2.1]])
    m = trimesh.util.concatenate([box, plate])
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    N, C = m.face_normals, V[F].mean(1)
    own = np.arange(len(F)) < len(box.faces)
    top = np.flatnonzero(own & (N[:, 2] > 0.99))
    side = np.flatnonzero(own & (N[:, 0] > 0.99))
    fs = make_facesets([[0, 0, 1.0], [1.0, 0, 0], [-0.6, 0, 0.8]], [top, side, top])
    labels = np.full(len(F), 1, dtype=np.int64)
    labels[top] = 0
    segment_of_face = labels.copy()
    got = unreachable(V, F, fs, segment_of_face, [0], min_distance=0.01)
    x = C[top, 0]
    # a ray along (-0.6, 0, 0.8) from x reaches the plate's height at x - 0.75
    expect = np.concatenate([x < 0.5, np.zeros(len(side), dtype=bool), (x - 0.75 > -0.2) & (x - 0.75 < 0.5)])
    np.testing.assert_array_equal(got, expect)
    assert got[: len(top)].sum() > 0 and got[len(top) + len(side):].sum() > 0
    assert not unreachable(V, F, fs, segment_of_face, [1], min_distance=0.01).any()


def _strips(n=9):
    """A flat grid cut into three strips across x: segments 0, 1, 2 (left to right)."""
    V, F = height_grid(n)
    x = V[F].mean(1)[:, 0]
    return V, F, np.digitize(x, [1 / 3, 2 / 3]).astype(np.int64)


def test_violating_segments_take_the_smaller_side_out_of_its_own_label_only():
    from pipeline.repair import violating_segments

    V, F, seg = _strips()
    m = len(F)
    seg = np.where(seg == 2, 1, seg)  # two segments: 0 (a third) and 1 (two thirds)
    every = np.arange(m)
    fs = make_facesets([[0, 0, 1.0], [0.1, 0, 1.0]], [every, every], n_faces=m)
    labels = seg.copy()
    lab = np.repeat(np.arange(2), np.diff(fs.members_indptr))
    g_i = np.flatnonzero(seg == 0)
    edge = np.array([[g_i[-1], np.flatnonzero(seg == 1)[0]]])
    got = violating_segments(fs, labels, seg, edge)
    np.testing.assert_array_equal(got, (lab == 0) & (seg[fs.members] == 0))
    assert not violating_segments(fs, labels, seg, np.zeros((0, 2), dtype=np.int64)).any()


def test_frozen_outside_keeps_far_faces_in_their_own_label_only():
    """On a 6x6 grid (two triangles per cell) every face in two labels: the
    memberships dropped are exactly the other label's, for faces more than
    one ring from the chosen face."""
    from pipeline.repair import frozen_outside
    from segment.geometry import face_graph

    V, F = height_grid(6)
    m = len(F)
    every = np.arange(m)
    fs = make_facesets([[0, 0, 1.0], [0.1, 0, 1.0]], [every, every], n_faces=m)
    labels = (np.arange(m) % 2).astype(np.int64)
    about = np.zeros(m, dtype=bool)
    about[14] = True
    g = face_graph(F)
    ring = {14} | set(g.dual_j[g.dual_i == 14]) | set(g.dual_i[g.dual_j == 14])
    got = frozen_outside(fs, g, labels, about, 1)
    lab = np.repeat(np.arange(2), np.diff(fs.members_indptr))
    far = ~np.isin(fs.members, list(ring))
    np.testing.assert_array_equal(got, far & (lab != labels[fs.members]))
    assert 2 <= len(ring) - 1 <= 3  # the face's edge neighbours
    assert not frozen_outside(fs, g, labels, np.ones(m, dtype=bool), 0).any()


def test_removal_rounds_are_skipped_above_the_size_limit_and_say_so(tmp_path, monkeypatch, sphere):
    """Above ROUND_MAX_FACES a mold run builds its pieces once and the report
    says why no round ran; below it, the rounds' history is reported."""
    import pipeline.run as run
    from pipeline.meshio import clean_mesh
    from pipeline.params import JobParams

    V, F = sphere
    mesh = clean_mesh(V, F)
    params = JobParams(direction_budget=60, restarts=1)
    below = run.run_pipeline(mesh, params, str(tmp_path / "below"), workers=1)
    assert "history" in below.report["removal_repair"]
    monkeypatch.setattr(run, "ROUND_MAX_FACES", len(F) - 1)
    above = run.run_pipeline(mesh, params, str(tmp_path / "above"), workers=1)
    rr = above.report["removal_repair"]
    assert rr["rounds"] == 0 and f"{len(F):,} faces" in rr["skipped"]
    assert f"{len(F):,} faces" in above.report["piece_merges"]["skipped"]
    assert below.report["piece_merges"]["pieces_after"] == len(below.pieces.solids)
    assert above.pieces is not None and len(above.pieces.solids) == 2
    # the repair rounds likewise: their budget is 0 above the limit, and the report says why
    assert "skipped" not in below.report["repair"]
    rp = above.report["repair"]
    assert rp["rounds"] == 0 and rp["history"] == [] and f"{len(F):,} faces" in rp["skipped"]
    assert run.repair_budget(len(F), params) == 0 < params.repair_rounds == run.repair_budget(len(F) - 1, params)


def test_a_local_round_relabels_only_near_the_faces_it_is_about():
    """Spot's labeling re-optimised over face sets frozen beyond 4 rings of one
    segment, after that segment's faces left its label: every face farther
    out keeps its label (the optimizer and the fragment merge honour the
    sets), and the faces that left their label now carry another one."""
    from helpers.meshes import data_path

    from pipeline.meshio import load_mesh
    from pipeline.repair import frozen_outside, take_out_memberships
    from segment.directions import DirectionOptions
    from segment.energy import EnergyOptions
    from segment.expansion import ExpansionOptions
    from segment.facesets import FaceSetOptions, compute_face_sets
    from segment.geometry import face_graph
    from segment.segments import segment_mesh

    m = load_mesh(data_path("spot.obj"))
    V, F = m.V_unit, m.F
    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=60)), rng=np.random.default_rng(0))
    opts = EnergyOptions(), ExpansionOptions(restarts=2, workers=1)
    first = segment_mesh(V, F, fs, *opts)
    sizes = np.bincount(first.segment_of_face)
    s = int(np.argsort(sizes)[len(sizes) // 2])  # a middling segment
    about = first.segment_of_face == s
    lab = np.repeat(np.arange(fs.n_labels), np.diff(fs.members_indptr))
    out, n = take_out_memberships(fs, about[fs.members] & (lab == first.labels[fs.members]))
    assert n > 0
    local, _ = take_out_memberships(out, frozen_outside(out, face_graph(F), first.labels, about, 4))
    again = segment_mesh(V, F, local, *opts, labels0=valid_start(local, first.labels))
    g = face_graph(F)
    near = about.copy()
    for _ in range(4):
        grow = near.copy()
        grow[g.dual_j[near[g.dual_i]]] = True
        grow[g.dual_i[near[g.dual_j]]] = True
        near = grow
    np.testing.assert_array_equal(again.labels[~near], first.labels[~near])
    left = about & (out.incidence(len(F)).tocsr()[np.arange(len(F)), first.labels].A1 == 0)
    assert left.any() and (again.labels[left] != first.labels[left]).all()
