"""Pieces too small to make and the neighbour each would join."""


import numpy as np
import trimesh
from helpers.facesets import make_facesets

from pipeline.merges import Merge, small_pieces
from segment.energy import EnergyOptions, SegmentationProblem
from segment.geometry import face_graph, face_normals_areas
from segment.segments import segmentation_of, segments_from_labels


def _sphere_with_a_speck():
    """An icosphere (radius 1) in an upper and a lower half, with its top
    triangle in a label of its own."""
    s = trimesh.creation.icosphere(4)
    V, F = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    z = V[F].mean(1)[:, 2]
    labels = np.where(z > 0, 0, 1).astype(np.int64)
    speck = int(np.argmax(z))  # the top triangle
    g = face_graph(F)
    labels[speck] = 2
    return V, F, g, labels, speck, z


def _posed(V, F, g, labels, speck, z, upper_members):
    """Face sets (+z holding ``upper_members``, -z the lower half, a tilted one
    the speck), their problem, and the labeling's segments and face areas."""
    fs = make_facesets([[0, 0, 1], [0, 0, -1], [0, 0.1, 1]], [upper_members, np.flatnonzero(z <= 0), [speck]])
    _, A = face_normals_areas(V, F)
    seg, seg_label = segments_from_labels(F, g, labels, A)
    return SegmentationProblem(V, F, g, fs, EnergyOptions()), seg, seg_label, A


def test_the_smallest_pieces_join_the_neighbour_whose_label_holds_them():
    V, F, g, labels, speck, z = _sphere_with_a_speck()
    upper = np.flatnonzero(z > 0)
    problem, seg, seg_label, A = _posed(V, F, g, labels, speck, z, upper)
    sp = small_pieces(V, F, g, problem, seg, seg_label)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    # only the speck is below (2% of the diagonal)^2; it joins the upper half's label
    assert sp.segments.tolist() == [seg[speck]]
    np.testing.assert_allclose(sp.areas, [A[speck]])
    assert A[speck] < (0.02 * diag) ** 2 < A[upper].sum()
    assert sp.targets.tolist() == [0]
    out = sp.relabeled(labels, seg)
    assert out[speck] == 0 and (np.delete(out, speck) == np.delete(labels, speck)).all()


def test_a_small_piece_no_neighbours_label_holds_stays():
    V, F, g, labels, speck, z = _sphere_with_a_speck()
    # the upper label does not hold the speck's face: no neighbour can take it
    problem, seg, seg_label, _ = _posed(V, F, g, labels, speck, z, np.setdiff1d(np.flatnonzero(z > 0), [speck]))
    sp = small_pieces(V, F, g, problem, seg, seg_label)
    assert sp.segments.tolist() == [seg[speck]] and sp.targets.tolist() == [-1]
    assert (sp.relabeled(labels, seg) == labels).all()
    # with a smaller threshold nothing is small
    assert len(small_pieces(V, F, g, problem, seg, seg_label, side=1e-4).segments) == 0


def test_a_result_is_no_worse_only_when_no_check_fails_more_often():
    from mold.certify import Reason, Verdict
    from pipeline.merges import failure_tally, no_worse

    def v(*checks):
        return Verdict(not checks, [Reason(c, c, {}) for c in checks], {})

    assert no_worse(v(), v())
    assert not no_worse(v(), v("shell"))  # a mold must stay a mold
    assert no_worse(v("shell", "removal"), v("removal"))
    assert no_worse(v("removal", "removal"), v("removal", "removal"))
    assert not no_worse(v("removal", "overlap"), v("removal", "removal"))  # traded one failure for another
    assert not no_worse(v("shell"), v("shell", "c2"))

    def shell(pairs):  # the shell check fails once, listing the pairs of pieces at its violating edges
        return Verdict(False, [Reason("shell", "", {"segment_pairs": [[0, k + 1] for k in range(pairs)],
                                                    "edges": [{}] * 3 * pairs})], {})

    assert failure_tally(shell(5)) == {"shell": 5} and failure_tally(v("shell", "removal")) == {"shell": 1,
                                                                                                 "removal": 1}
    assert no_worse(shell(5), shell(5)) and no_worse(shell(5), shell(1))
    assert not no_worse(shell(1), shell(5))  # more pairs of pieces that cannot come apart


def test_merge_candidates_offer_only_labels_that_hold_the_whole_piece_and_cost_fewest_hard_terms_first():
    from pipeline.merges import merge_candidates

    V, F, g, labels, speck, z = _sphere_with_a_speck()
    lower = np.flatnonzero(z <= 0)
    problem, seg, seg_label, _ = _posed(V, F, g, labels, speck, z, np.flatnonzero(z > 0))
    cands = merge_candidates(problem, g, labels, seg, seg_label)
    # the speck may join the upper half; neither half fits in another label's set
    assert cands == [Merge((int(seg[speck]),), 0)]
    # once the upper label also holds the lower half, the lower half may join it
    # too, after the speck: the speck's move heals the seam (a hard term the
    # labeling has), the lower half's leaves it
    problem2, _, _, _ = _posed(V, F, g, labels, speck, z, np.arange(len(F)))
    assert problem2.energy(labels).hard_violations == 1
    cands2 = merge_candidates(problem2, g, labels, seg, seg_label)
    assert cands2 == [Merge((int(seg[speck]),), 0), Merge((int(seg[lower[0]]),), 0)]


def test_two_neighbours_may_take_a_third_label_that_holds_them_both(monkeypatch):
    """The upper half in two quarters (labels tilted to +x and -x) and a +z
    label holding the whole half: the two quarters may take +z together, and
    only the label that marks none of their faces is offered first."""
    from pipeline.merges import holding, merge_candidates

    s = trimesh.creation.icosphere(3)
    V, F = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    c = V[F].mean(1)
    g = face_graph(F)
    up, low = np.flatnonzero(c[:, 2] > 0), np.flatnonzero(c[:, 2] <= 0)
    east, west = up[c[up, 0] > 0], up[c[up, 0] <= 0]
    labels = np.zeros(len(F), dtype=np.int64)
    labels[west], labels[low] = 1, 2
    fs = make_facesets([[1, 0, 1], [-1, 0, 1], [0, 0, -1], [0, 0, 1], [0, 0.2, 1]],
                       [east, west, low, up, up], [[], [], [], [], [up[0]]])
    _, A = face_normals_areas(V, F)
    seg, seg_label = segments_from_labels(F, g, labels, A)
    problem = SegmentationProblem(V, F, g, fs, EnergyOptions())
    full, marked = holding(problem, seg, len(seg_label))
    e, w, lo = seg[east[0]], seg[west[0]], seg[low[0]]
    assert np.flatnonzero(full[e]).tolist() == [0, 3, 4] and np.flatnonzero(full[w]).tolist() == [1, 3, 4]
    assert np.flatnonzero(full[lo]).tolist() == [2]
    assert marked[e, 4] + marked[w, 4] == 1 and marked[:, :4].sum() == 0  # up[0], in label 4 only
    monkeypatch.setattr("pipeline.merges.HOLDING_CHUNK", 7)  # in passes of 7 memberships: the same table
    full7, marked7 = holding(problem, seg, len(seg_label))
    assert (full7 == full).all() and (marked7 == marked).all()
    members = [fs.faces_of(k) for k in range(fs.n_labels)]  # the same from the face sets themselves
    assert all(full[s_, k] == np.isin(np.flatnonzero(seg == s_), members[k]).all()
               for s_ in range(len(seg_label)) for k in range(fs.n_labels))
    cands = merge_candidates(problem, g, labels, seg, seg_label)
    pair = tuple(sorted((int(seg[east[0]]), int(seg[west[0]]))))
    assert cands[:2] == [Merge(pair, 3), Merge(pair, 4)]  # the unmarked label first
    assert len(cands) == 2  # no label holds a quarter with the lower half
    assert merge_candidates(problem, g, labels, seg, seg_label, pair_labels=1) == [Merge(pair, 3)]


def test_a_sphere_split_in_three_is_merged_back_to_two_pieces_and_stays_a_mold(tmp_path, sphere):
    """A band around one half's pole is put in another label whose face set
    holds it: the merge gives the band back, and the result is the sphere's
    two-piece mold again, checked by the verdict."""
    from pipeline.inputs import resolve_inputs
    from pipeline.merges import merge_pieces
    from pipeline.meshio import clean_mesh
    from pipeline.options import stage_options
    from pipeline.params import JobParams
    from pipeline.run import run_pipeline
    from pipeline.stages import SegmentationStage, no_progress, run_certify, run_deformation, run_pieces

    mesh = clean_mesh(*sphere)
    params = JobParams(direction_budget=60, restarts=1)
    res = run_pipeline(mesh, params, str(tmp_path), workers=1)
    assert res.segmentation is not None and res.segmentation.segmentation.n_segments == 2
    fs, sg, g = res.facesets.facesets, res.segmentation.segmentation, res.segmentation.graph
    c = mesh.V[mesh.F].mean(1) - mesh.V.mean(0)
    z = c @ sg.segment_directions[0] / np.linalg.norm(c, axis=1)
    band = np.flatnonzero((sg.segment_of_face == 0) & (z < 0.9) & (z > 0.7))
    other = [k for k in range(fs.n_labels) if k != sg.seg_label[0] and np.isin(band, fs.faces_of(k)).all()]
    assert len(band) and other
    labels = sg.labels.copy()
    labels[band] = other[0]
    opts = stage_options(params, 1)
    inputs = resolve_inputs(mesh, params, opts.fabrication, None)
    problem = SegmentationProblem(mesh.V_unit, mesh.F, g, fs, opts.energy)
    split = segmentation_of(mesh.V_unit, mesh.F, problem, g, labels, sg.expansion, {})
    assert split.n_segments == 4  # the cap inside the band, the band, the rest of the half, the other half
    dfm = run_deformation(mesh, split, opts, inputs)
    asm = run_pieces(mesh, split, dfm, opts, None, None)
    segs, dfm2, asm2, pm = merge_pieces(mesh, fs, SegmentationStage(split, g, None), dfm, asm, opts, inputs,
                                        params, no_progress)
    assert pm["pieces_before"] == 4 and pm["pieces_after"] == 2 == len(asm2.solids), pm["trials"]
    assert all(t["failed_checks"] == {} for t in pm["trials"] if t["kept"])
    verdict = run_certify(mesh, segs.segmentation, dfm2, asm2, None, opts, inputs.max_deviation)
    assert verdict.manufacturable, verdict.reasons
