import numpy as np
import pytest
import trimesh
from helpers.meshes import fold_surface, unit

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
    from helpers.meshes import height_grid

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


# --- winding-number marks (the pipeline's method) ---------------------------


@pytest.mark.slow  # 6-8 s
def test_winding_fold_and_torus_match_bruteforce():
    """Face for face against the shapely all-pairs reference: the fold (front
    faces, and all faces with the flipped ones) and a torus, whose inner
    front half is hidden by its outer front half."""
    m = trimesh.creation.torus(major_radius=1.0, minor_radius=0.35, major_sections=24, minor_sections=10)
    torus = (unit(m.vertices), np.asarray(m.faces, dtype=np.int64))
    for (V, F), seed in ((fold_surface(), 4), (torus, 5)):
        N, _ = face_normals_areas(V, F)
        overlapped = 0
        for d in np.r_[[[0, 0, 1.0], [0, 0, -1.0]], _random_dirs(5, seed)]:
            for idx in (np.flatnonzero(N @ d >= 0), np.arange(len(F))):
                got = occlusion_marks(V, F[idx], N[idx], d, method="winding")
                ref = (N[idx] @ d < -1e-9) | overlapped_faces_bruteforce(V, F[idx], d)
                np.testing.assert_array_equal(got, ref)
                overlapped += int((got & (N[idx] @ d >= 0)).sum())
        assert overlapped > 0  # front faces really are hidden


@pytest.mark.parametrize("name", ["spot", "fandisk", "rocker-arm"])
def test_winding_matches_pairwise_on_real_meshes(name):
    """The winding-number marks equal the all-overlapping-pairs grid marks on
    real meshes, for the front half and for the whole mesh."""
    from helpers.meshes import data_path

    from pipeline.meshio import load_mesh

    mesh = load_mesh(data_path(f"{name}.obj"))
    V, F = mesh.V_unit, mesh.F
    N, _ = face_normals_areas(V, F)
    marked = 0
    for d in _random_dirs(6, 7):
        for idx in (np.flatnonzero(N @ d >= 0), np.arange(len(F))):
            got = occlusion_marks(V, F[idx], N[idx], d, method="winding")
            np.testing.assert_array_equal(got, occlusion_marks(V, F[idx], N[idx], d, method="pairwise"))
            marked += int(got.sum())
    assert marked > 0


def test_winding_stacked_squares():
    """Hand-made layers: two unit squares of two triangles each, the upper one
    shifted by (0.5, 0.5): exactly the faces meeting the shared quarter are
    covered twice. A third, disjoint square is never marked."""
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    V = np.concatenate([
        np.c_[sq, np.zeros(4)],
        np.c_[sq + 0.5, np.full(4, 1.0)],
        np.c_[sq + [3.0, 0.0], np.zeros(4)],
    ])
    F = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7], [8, 9, 10], [8, 10, 11]])
    N, _ = face_normals_areas(V, F)
    d = np.array([0.0, 0.0, 1.0])
    got = occlusion_marks(V, F, N, d)
    # each triangle of the two stacked squares meets the shared quarter
    # [0.5, 1]^2 with positive area (each holds half of it)
    np.testing.assert_array_equal(got, overlapped_faces_bruteforce(V, F, d))
    assert got[:4].all() and not got[4:].any()
