"""Pieces too small to make and the neighbour each would join."""

import numpy as np
import trimesh
from helpers.facesets import make_facesets

from pipeline.merges import small_pieces
from segment.geometry import face_graph, face_normals_areas
from segment.segments import segments_from_labels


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


def test_the_smallest_pieces_join_the_neighbour_whose_label_holds_them():
    V, F, g, labels, speck, z = _sphere_with_a_speck()
    upper, lower = np.flatnonzero(z > 0), np.flatnonzero(z <= 0)
    fs = make_facesets([[0, 0, 1], [0, 0, -1], [0, 0.1, 1]], [upper, lower, [speck]])
    _, A = face_normals_areas(V, F)
    seg, seg_label = segments_from_labels(F, g, labels, A)
    sp = small_pieces(V, F, g, fs, seg, seg_label)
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
    upper, lower = np.flatnonzero(z > 0), np.flatnonzero(z <= 0)
    # the upper label does not hold the speck's face: no neighbour can take it
    fs = make_facesets([[0, 0, 1], [0, 0, -1], [0, 0.1, 1]], [np.setdiff1d(upper, [speck]), lower, [speck]])
    _, A = face_normals_areas(V, F)
    seg, seg_label = segments_from_labels(F, g, labels, A)
    sp = small_pieces(V, F, g, fs, seg, seg_label)
    assert sp.segments.tolist() == [seg[speck]] and sp.targets.tolist() == [-1]
    assert (sp.relabeled(labels, seg) == labels).all()
    # with a smaller threshold nothing is small
    assert len(small_pieces(V, F, g, fs, seg, seg_label, side=1e-4).segments) == 0
