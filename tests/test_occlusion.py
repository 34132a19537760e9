import numpy as np
import pytest
import trimesh

from conftest import fold_surface, unit
from segment.geometry import face_normals_areas
from segment.occlusion import (
    occlusion_marks,
    overlapped_faces,
    overlapped_faces_bruteforce,
    project_triangles,
    triangles_overlap,
)


def _tri_pair(P, Q):
    T = np.array([P, Q], dtype=np.float64)
    a = T[:, 1] - T[:, 0]
    b = T[:, 2] - T[:, 0]
    cw = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0] < 0
    T[cw] = T[cw][:, ::-1]
    return T


@pytest.mark.parametrize(
    "P,Q,expected",
    [
        ([(0, 0), (1, 0), (0, 1)], [(1, 0), (0, 1), (1, 1)], False),  # shared edge
        ([(0, 0), (1, 0), (0, 1)], [(1, 0), (2, 0), (2, 1)], False),  # shared vertex
        ([(0, 0), (1, 0), (0, 1)], [(0.2, 0.2), (2, 0.2), (0.2, 2)], True),  # overlap
        ([(0, 0), (1, 0), (0, 1)], [(0, 0), (1, 0), (0.2, 0.5)], True),  # shared edge, same side
        ([(0, 0), (4, 0), (0, 4)], [(1, 1), (2, 1), (1, 2)], True),  # containment
        ([(0, 0), (1, 0), (0, 1)], [(0, 0), (-1, 1), (-1, -1)], False),  # vertex touch, apart
        ([(0, 0), (2, 0), (1, 1)], [(-10, 1.5), (10, 1.5), (0, 2)], False),  # separated by Q's edge
    ],
)
def test_pair_predicate(P, Q, expected):
    T = _tri_pair(P, Q)
    assert triangles_overlap(T, 0, 1, 1e-14) is expected


def _random_dirs(n, seed):
    rng = np.random.default_rng(seed)
    D = rng.normal(size=(n, 3))
    return D / np.linalg.norm(D, axis=1, keepdims=True)


def test_fold_matches_bruteforce():
    V, F = fold_surface()
    hits = 0
    for d in np.r_[[[0, 0, 1.0], [0, 0, -1.0]], _random_dirs(6, 1)]:
        fast = overlapped_faces(V, F, d)
        ref = overlapped_faces_bruteforce(V, F, d)
        np.testing.assert_array_equal(fast, ref)
        hits += fast.sum()
    assert hits > 0  # the fold really overlaps itself


def test_torus_matches_bruteforce():
    m = trimesh.creation.torus(major_radius=1.0, minor_radius=0.35, major_sections=24, minor_sections=10)
    V, F = unit(m.vertices), np.asarray(m.faces, dtype=np.int64)
    N, _ = face_normals_areas(V, F)
    for d in _random_dirs(3, 2):
        front = np.flatnonzero(N @ d >= 0)
        fast = overlapped_faces(V, F[front], d)
        ref = overlapped_faces_bruteforce(V, F[front], d)
        np.testing.assert_array_equal(fast, ref)
        # whole torus, flipped faces included
        np.testing.assert_array_equal(overlapped_faces(V, F, d), overlapped_faces_bruteforce(V, F, d))
        assert fast.any()  # the inner front half is hidden by the outer front half


def test_flat_grid_has_no_marks():
    from conftest import height_grid

    V, F = height_grid(12, lambda x, y: 0.1 * np.sin(3 * x) * np.cos(2 * y))
    N, _ = face_normals_areas(V, F)
    assert not occlusion_marks(V, F, N, np.array([0, 0, 1.0])).any()
    # seen from below every face is flipped
    assert occlusion_marks(V, F, N, np.array([0, 0, -1.0])).all()


def test_projection_orientation():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
    F = np.array([[0, 1, 2]])
    _, a_up = project_triangles(V, F, np.array([0, 0, 1.0]))
    _, a_dn = project_triangles(V, F, np.array([0, 0, -1.0]))
    assert a_up[0] > 0 and a_dn[0] < 0
