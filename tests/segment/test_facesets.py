import numpy as np
import pytest
from helpers.meshes import height_grid

from segment.directions import (
    DirectionOptions,
    fibonacci_sphere,
    local_maxima,
    sample_directions,
)
from segment.facesets import FaceSetOptions, compute_face_sets
from segment.geometry import connected_components, face_graph, face_normals_areas


def test_sphere_one_hemisphere_per_direction(sphere):
    V, F = sphere
    N, _ = face_normals_areas(V, F)
    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=40)))
    # exactly one face set per sampled direction, and it is that hemisphere
    assert fs.n_labels == len(fs.sampled) >= 40
    for j in range(fs.n_labels):
        d = fs.label_directions[j]
        expected = np.flatnonzero(N @ d >= -1e-9)
        np.testing.assert_array_equal(fs.faces_of(j), expected)
    assert not fs.marked.any()
    assert np.all(np.diff(fs.members_indptr) > 0)


def _dented_grid():
    """A grid z=0 with a sheared bump: where the shear folds the surface the
    faces point down (flipped for d=+z), forming small complement islands."""

    def fn(x, y):
        return 0.0 * x

    V, F = height_grid(40, fn)
    c = np.array([0.5, 0.5])
    r = np.linalg.norm(V[:, :2] - c, axis=1)
    bump = np.exp(-((r / 0.08) ** 2))
    V = V.copy()
    V[:, 0] += 0.12 * bump  # shear in x: dx'/dx < 0 on the far side of the bump
    V[:, 2] += 0.05 * bump
    return V, F


def _complement_pa(V, F, d):
    N, A = face_normals_areas(V, F)
    s = N @ d
    back = np.flatnonzero(s < 0)
    g = face_graph(F)
    keep = (s[g.dual_i] < 0) & (s[g.dual_j] < 0)
    n, lab = connected_components(len(F), g.dual_i[keep], g.dual_j[keep])
    comps = np.unique(lab[back])
    return [float((A * np.abs(s))[lab == c].sum()) for c in comps], back


def test_gamma_absorbs_dent_only_above_its_area():
    V, F = _dented_grid()
    d = np.array([0.0, 0.0, 1.0])
    pas, back = _complement_pa(V, F, d)
    assert len(back) > 0 and len(pas) >= 1
    total = sum(pas)
    big = compute_face_sets(V, F, FaceSetOptions(gamma=max(pas) * 1.01, min_set_area=0), fixed_directions=d[None])
    main = int(np.argmax(big.area))
    assert np.isin(back, big.faces_of(main)).all()
    flipped_in_main = big.flipped[big.members_indptr[main] : big.members_indptr[main + 1]]
    assert flipped_in_main.sum() == len(back)
    assert big.marked[big.members_indptr[main] : big.members_indptr[main + 1]][flipped_in_main].all()
    small = compute_face_sets(V, F, FaceSetOptions(gamma=min(pas) * 0.99, min_set_area=0), fixed_directions=d[None])
    main = int(np.argmax(small.area))
    assert not np.isin(back, small.faces_of(main)).any()
    assert total > 0


def test_depth_budget_keeps_a_deep_dent_out_and_a_shallow_one_in():
    """Two dents of the same footprint: the relaxation's deformation budget
    admits the shallow one's overhang and refuses the deep one's, whatever gamma."""
    V, F = _dented_grid()
    d = np.array([0.0, 0.0, 1.0])
    pas, back = _complement_pa(V, F, d)
    gamma = max(pas) * 1.01
    depth = V[np.unique(F[back])] @ d
    extent = float(depth.max() - depth.min())
    need = min(extent, float(np.sqrt(max(pas) / np.pi)))
    for budget, absorbed in ((need * 1.01, True), (need * 0.5, False)):
        fs = compute_face_sets(V, F, FaceSetOptions(gamma=gamma, min_set_area=0, max_depth=budget),
                               fixed_directions=d[None])
        main = int(np.argmax(fs.area))
        assert np.isin(back, fs.faces_of(main)).all() == absorbed, budget


def test_every_face_covered_and_csr_sorted():
    from helpers.meshes import fold_surface

    V, F = fold_surface()
    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=30)))
    covered = np.zeros(len(F), bool)
    covered[fs.members] = True
    assert covered.all()
    for j in range(fs.n_labels):
        f = fs.faces_of(j)
        assert np.all(np.diff(f) > 0)
    assert fs.marked.shape == fs.members.shape
    # flipped implies marked
    assert not (fs.flipped & ~fs.marked).any()


def test_fibonacci_near_uniform():
    D = fibonacci_sphere(600, np.random.default_rng(3))
    np.testing.assert_allclose(np.linalg.norm(D, axis=1), 1.0)
    assert np.linalg.norm(D.mean(axis=0)) < 0.01
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(D).query(D, k=2)
    nn = dist[:, 1]
    assert nn.max() / nn.min() < 2.0  # no clumps, no gaps


def test_adaptive_refinement_goes_to_peaks():
    peak = np.array([0.0, 0.6, 0.8])

    def score(D):
        return np.exp(8 * (D @ peak))

    D, s = sample_directions(score, DirectionOptions(budget=200, adaptive_fraction=0.5), np.random.default_rng(0))
    assert len(D) == 200
    new = D[100:]
    # refined directions cluster around the single maximum
    spacing = np.sqrt(4 * np.pi / 100)
    # all within the cap around the sampled peak, or its antipode (the set is symmetric)
    assert np.min(np.abs(new @ peak)) > np.cos(2 * spacing)
    assert np.sum(new @ peak > 0) == len(new) // 2
    assert np.mean(D[:100] @ peak > np.cos(2 * spacing)) < 0.2  # the uniform set is not
    assert np.all(local_maxima(D[:100], s[:100], 8).size >= 1)


def test_directions_antipodal():
    D = fibonacci_sphere(40, np.random.default_rng(1))
    np.testing.assert_allclose(D[20:], -D[:20])


def test_same_seed_same_directions():
    a = fibonacci_sphere(50, np.random.default_rng(7))
    b = fibonacci_sphere(50, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)


def _reference_sets(V, F, d, gamma, max_depth=np.inf):
    """Sec. 4.1 straight from the definition, on faces: each front component
    plus every complement component touching it with projected area < gamma
    (and an estimated displacement min(extent along d, sqrt(area / pi)) of at
    most ``max_depth``)."""
    N, A = face_normals_areas(V, F)
    s = N @ d
    front = s >= -1e-9
    g = face_graph(F)
    both = front[g.dual_i] & front[g.dual_j]
    _, comp = connected_components(len(F), g.dual_i[both], g.dual_j[both])
    pa = A * np.abs(s)
    sets = []
    for c in np.unique(comp[front]):
        inside = front & (comp == c)
        out = ~inside
        keep = out[g.dual_i] & out[g.dual_j]
        _, lab = connected_components(len(F), g.dual_i[keep], g.dual_j[keep])
        cross = inside[g.dual_i] != inside[g.dual_j]
        touching = np.unique(np.where(inside[g.dual_i[cross]], lab[g.dual_j[cross]], lab[g.dual_i[cross]]))
        comp_pa = np.bincount(lab[out], weights=pa[out], minlength=len(F))
        h = V[F] @ d  # (m, 3) corner heights
        lo = np.full(len(F), np.inf)
        hi = np.full(len(F), -np.inf)
        np.minimum.at(lo, lab[out], h[out].min(axis=1))
        np.maximum.at(hi, lab[out], h[out].max(axis=1))
        depth = np.minimum(hi - lo, np.sqrt(comp_pa / np.pi))
        small = touching[(comp_pa[touching] < gamma) & (depth[touching] <= max_depth)]
        sets.append(np.flatnonzero(inside | (out & np.isin(lab, small))))
    return sets


@pytest.mark.parametrize("max_depth", [np.inf, 0.004])
def test_relaxed_sets_match_definition_on_real_mesh(max_depth):
    """The component-graph relaxation (articulation points of the front/back
    component graph) gives exactly the sets of the face-level definition,
    with and without the deformation budget; the sets it drops are dominated:
    inside a kept set of the same direction that marks none of their faces.
    Marks equal the pairwise reference."""
    from helpers.meshes import data_path

    from pipeline.meshio import load_mesh
    from segment.occlusion import occlusion_marks

    mesh = load_mesh(data_path("spot.obj"))
    V, F = mesh.V_unit, mesh.F
    N, _ = face_normals_areas(V, F)
    rng = np.random.default_rng(3)
    D = rng.normal(size=(4, 3))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    absorbed = 0
    for d in D:
        opts = FaceSetOptions(gamma=0.01, min_set_area=0, max_depth=max_depth)
        fs = compute_face_sets(V, F, opts, fixed_directions=d[None])
        mine = np.flatnonzero(fs.direction_index == 0)  # later ones only cover leftover faces
        got = {tuple(fs.faces_of(j)) for j in mine}
        ref = {tuple(x) for x in _reference_sets(V, F, d, 0.01, max_depth)}
        assert got <= ref
        for j in mine:
            f = fs.faces_of(j)
            mk = fs.marked[fs.members_indptr[j] : fs.members_indptr[j + 1]]
            np.testing.assert_array_equal(mk, occlusion_marks(V, F[f], N[f], d, method="pairwise"))
            absorbed += int((N[f] @ d < -1e-9).sum())
        for r in ref - got:
            r = np.array(r)
            hosts = [j for j in mine if np.isin(r, fs.faces_of(j)).all()]
            assert hosts, "a dropped set must lie inside a kept one"
            j = hosts[0]
            pos = np.searchsorted(fs.faces_of(j), r)
            assert not fs.marked[fs.members_indptr[j] + pos].any()
    assert absorbed > 0  # relaxation really happened


def test_kept_slivers_get_their_marks():
    """Sets below min_set_area are marked lazily, only when kept to cover a
    face. A sphere plus a small second body (a fold, 5e-4 in area, below the
    default 1e-3): the fold's sets are all slivers and must be kept, with
    the same marks as the pairwise reference."""
    import trimesh
    from helpers.meshes import fold_surface

    from segment.occlusion import occlusion_marks

    s = trimesh.creation.icosphere(subdivisions=2)
    Vf, Ff = fold_surface()
    V = np.concatenate([np.asarray(s.vertices) * 0.5 + 0.5, Vf * 0.05 + 1.2])
    F = np.concatenate([np.asarray(s.faces), Ff + len(s.vertices)]).astype(np.int64)
    N, _ = face_normals_areas(V, F)
    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=16)))
    fold = np.arange(len(s.faces), len(F))
    covered = np.zeros(len(F), bool)
    covered[fs.members] = True
    assert covered[fold].all()
    slivers = marked = 0
    for j in range(fs.n_labels):
        f = fs.faces_of(j)
        mk = fs.marked[fs.members_indptr[j] : fs.members_indptr[j + 1]]
        np.testing.assert_array_equal(mk, occlusion_marks(V, F[f], N[f], fs.label_directions[j], method="pairwise"))
        if fs.area[j] < 1e-3:
            slivers += 1
            marked += int(mk.sum())
    assert slivers > 0 and marked > 0  # slivers were kept, and their marks computed


def test_antipodal_pair_equals_two_directions():
    """d and -d computed together (shared components, mirrored projection)
    give exactly the sets and marks of computing each alone; a cube seen
    along +z has edge-on side faces (front for both), which takes the
    separate path and must agree too."""
    import trimesh
    from helpers.meshes import data_path

    from pipeline.meshio import load_mesh
    from segment.facesets import antipodal_face_sets, direction_face_sets
    from segment.geometry import face_neighbours

    spot = load_mesh(data_path("spot.obj"))
    box = trimesh.creation.box()
    cases = [
        (spot.V_unit, spot.F, np.array([0.3, -0.5, 0.7])),
        (np.asarray(box.vertices) + 0.5, np.asarray(box.faces, dtype=np.int64), np.array([0.0, 0.0, 1.0])),
    ]
    for V, F, d in cases:
        d = d / np.linalg.norm(d)
        N, A = face_normals_areas(V, F)
        g = face_graph(F)
        nbr = face_neighbours(F, g)
        pair = antipodal_face_sets(V, F, N, A, g, d, 0.05, nbr=nbr)
        for got, dd in zip(pair, (d, -d), strict=False):
            ref = direction_face_sets(V, F, N, A, g, dd, 0.05, nbr=nbr)
            for k in ("indptr", "members", "marked", "flipped", "has_marks"):
                np.testing.assert_array_equal(getattr(got, k), getattr(ref, k))
            np.testing.assert_allclose(got.area, ref.area)
            assert got.n_sets >= 1
