import numpy as np
import pytest
import trimesh

from mold.pieces import Solid, machine_transform, removal_analysis, solid_checks, sweep_solid, to_manifold


def _sphere_halves():
    m = trimesh.creation.icosphere(3, radius=1.0)
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    n = np.asarray(m.face_normals)
    top = F[n[:, 2] >= 0]
    bot = F[n[:, 2] < 0]
    return V, F, top, bot


def test_sphere_two_half_shells():
    V, F, top, bot = _sphere_halves()
    up, dn = np.array([0, 0, 1.0]), np.array([0, 0, -1.0])
    a = sweep_solid(V, top, up, 0.3)
    b = sweep_solid(V, bot, dn, 0.3)
    for s in (a, b):
        c = solid_checks(s)
        assert c["watertight"] and c["volume"] > 0
        assert to_manifold(s).status().name == "NoError"
    ma, mb, ms = to_manifold(a), to_manifold(b), to_manifold(Solid(V, F))
    assert (ma ^ mb).volume() < 1e-6  # no overlap between the shells
    assert (ma ^ ms).volume() < 1e-6 and (mb ^ ms).volume() < 1e-6  # nor with the cast
    # together with the sphere they fill the prism over the sphere's silhouette:
    # volume(pieces) + volume(sphere) == volume of the union of all three
    union = (ma + mb + ms).volume()
    # (tolerance 0.1%: manifold3d works in float32 and re-meshes coplanar walls)
    assert union == pytest.approx(ma.volume() + mb.volume() + ms.volume(), rel=1e-3)
    # the cavity is the sphere: the pieces' cavity faces are exactly the sphere's faces
    assert len(a.F) + len(b.F) > len(F)
    rem = removal_analysis([a, b], np.array([up, dn]), Solid(V, F), eps=1e-4)
    assert all(r["removable"] and not r["blocked_by_cast"] for r in rem)


def test_interlocking_pieces_are_reported():
    """Two flat strips side by side (plane z = 0), the left one pulled toward +x,
    the right one toward -x (both tilted up): each piece runs into the other."""

    def strip(x0, x1):
        V = np.array([[x0, 0, 0], [x1, 0, 0], [x1, 1, 0], [x0, 1, 0]], float)
        return V, np.array([[0, 1, 2], [0, 2, 3]])

    VL, FL = strip(-1, 0)
    VR, FR = strip(0, 1)
    dl = np.array([0.6, 0, 1.0]) / np.linalg.norm([0.6, 0, 1.0])
    dr = np.array([-0.6, 0, 1.0]) / np.linalg.norm([0.6, 0, 1.0])
    # contact wall vertical at x = 0: build both pieces as straight prisms
    L = sweep_solid(VL, FL, np.array([0, 0, 1.0]), 0.5)
    R = sweep_solid(VR, FR, np.array([0, 0, 1.0]), 0.5)
    rem = removal_analysis([L, R], np.array([dl, dr]), None, eps=1e-4)
    assert rem[0]["blocked_by"] == [1] and rem[1]["blocked_by"] == [0]
    assert not rem[0]["removable"] and not rem[1]["removable"]
    # pulled apart (left to -x, right to +x) they come free, in some order
    rem2 = removal_analysis([L, R], np.array([dr * [1, 1, 1], dl]), None, eps=1e-4)
    assert all(r["removable"] for r in rem2)


def test_mill_frame_height_field_positive_octant():
    V, F, top, bot = _sphere_halves()
    d = np.array([0, 0, -1.0])
    piece = sweep_solid(V, bot, d, 0.2)  # mold piece under the sphere
    T = machine_transform(-d, piece.V)  # tool comes from the cast side
    W = piece.V @ T[:3, :3].T + T[:3, 3]
    assert np.all(W >= -1e-12)
    np.testing.assert_allclose(W.min(0), 0.0, atol=1e-12)
    tm = trimesh.Trimesh(W, piece.F, process=False)
    # every vertical line through the footprint meets the surface exactly twice
    rng = np.random.default_rng(0)
    lo, hi = W.min(0), W.max(0)
    xy = rng.uniform(lo[:2], hi[:2], size=(300, 2))
    r = np.linalg.norm(xy - (lo[:2] + hi[:2]) / 2, axis=1)
    xy = xy[r < 0.95 * (hi[0] - lo[0]) / 2]
    origins = np.c_[xy, np.full(len(xy), hi[2] + 1.0)]
    locs, idx, _ = tm.ray.intersects_location(origins, np.tile([0, 0, -1.0], (len(xy), 1)), multiple_hits=True)
    counts = np.bincount(idx, minlength=len(xy))
    assert np.all(counts == 2)
    # the lower hit is the flat base on the machine bed (z = 0)
    zmin = np.full(len(xy), np.inf)
    np.minimum.at(zmin, idx, locs[:, 2])
    np.testing.assert_allclose(zmin, 0.0, atol=1e-9)


def _mold_pieces(V, F, seg, D, width, wall):
    from mold.pieces import contact_walls

    cw = contact_walls(V, F, seg, D, width)
    return cw, [sweep_solid(cw.patch_V[s], cw.patch_faces[s], D[s], wall) for s in range(len(D))]


def test_sphere_contact_walls_seal_the_cavity():
    """Two half-shells with shared contact walls: watertight, touching along the
    walls (one connected mold, no overlap), enclosing exactly the sphere; the
    bare sweeps only touch along the seam line, so their cavity leaks."""
    from mold.pieces import cavity_check, shell_volumes, signed_volume

    V, F, top, bot = _sphere_halves()
    n = np.asarray(trimesh.Trimesh(V, F, process=False).face_normals)
    seg = (n[:, 2] < 0).astype(np.int64)
    D = np.array([[0, 0, 1.0], [0, 0, -1.0]])
    cw, (a, b) = _mold_pieces(V, F, seg, D, 0.2, 0.3)
    assert cw.blocking_edges.tolist() == [0, 0]
    for s in (a, b):
        c = solid_checks(s)
        assert c["watertight"] and c["volume"] > 0
    ma, mb = to_manifold(a), to_manifold(b)
    assert (ma ^ mb).volume() < 1e-9
    sphere_volume = signed_volume(V, F)
    cav = cavity_check([ma, mb], sphere_volume)
    assert cav["relative_difference"] < 1e-6 and cav["trapped_gaps"] == 0
    # each wall triangle of one piece is a wall triangle of the other, wound the other way
    ka, kb = int((seg == 0).sum()), int((seg == 1).sum())

    def canon(t):
        return tuple(int(x) for x in np.roll(t, -np.argmin(t)))

    wa = {canon(cw.patch_global[0][t]) for t in cw.patch_faces[0][ka:]}
    wb = {canon(cw.patch_global[1][t][::-1]) for t in cw.patch_faces[1][kb:]}
    assert wa == wb and len(wa) == 2 * cw.seam_edges
    # the two pieces form one connected solid with one void, the sphere
    U = (ma + mb).to_mesh()
    vols = shell_volumes(np.asarray(U.vert_properties, dtype=np.float64)[:, :3],
                         np.asarray(U.tri_verts, dtype=np.int64))
    assert (vols > 0).sum() == 1 and (vols < 0).sum() == 1
    rem = removal_analysis([a, b], D, Solid(V, F), eps=1e-4)
    assert all(r["removable"] for r in rem)
    # without walls the same cut leaves no enclosed cavity
    bare = [to_manifold(sweep_solid(V, F[seg == s], D[s], 0.3)) for s in range(2)]
    assert cavity_check(bare, sphere_volume)["cavity_volume"] == 0.0


def _flat_seam():
    """A 2 x 1 strip of the plane z = 0 (8 triangles), segment 0 at x < 0, 1 at x > 0."""
    xs = np.linspace(-1, 1, 5)
    V = np.array([[x, y, 0.0] for y in (0.0, 1.0) for x in xs])
    F = np.array([t for i in range(4) for t in ([i, i + 1, i + 6], [i, i + 6, i + 5])], dtype=np.int64)
    return V, F, (V[F].mean(1)[:, 0] > 0).astype(np.int64)


def test_contact_wall_sign_follows_eq4():
    """A flat seam (plane z = 0 split at x = 0): pieces pulled apart along +-x
    tilted up slide off the vertical wall; pulled toward each other they block."""
    from mold.pieces import contact_walls

    V, F, seg = _flat_seam()
    apart = np.array([[-0.5, 0, 1.0], [0.5, 0, 1.0]])
    toward = np.array([[0.5, 0, 1.0], [-0.5, 0, 1.0]])
    apart /= np.linalg.norm(apart, axis=1, keepdims=True)
    toward /= np.linalg.norm(toward, axis=1, keepdims=True)
    ok = contact_walls(V, F, seg, apart, 0.3)
    bad = contact_walls(V, F, seg, toward, 0.3, where_blocking="wall")
    assert ok.blocking_edges.tolist() == [0, 0]
    assert bad.blocking_edges.tolist() == [1, 1]  # the one seam edge, for both pieces
    # the wall runs up from the seam, square to the surface where both can slide off
    rim = ok.V[len(V) :]
    np.testing.assert_allclose(rim[:, 0], 0.0, atol=0.3 * np.sin(np.deg2rad(3)) + 1e-12)
    assert np.all(rim[:, 2] > 0)


def _run_mold(tmp_path, mesh_path, **params):
    from pipeline.meshio import load_mesh
    from pipeline.params import JobParams
    from pipeline.run import run_pipeline

    mesh = load_mesh(str(mesh_path))
    run_pipeline(
        mesh, JobParams(**{"restarts": 1, "arap_iterations": 10, **params}), str(tmp_path / "out")
    )
    import json

    return json.loads((tmp_path / "out" / "report.json").read_text())


def test_cube_mold_pieces(tmp_path):
    """A 20 mm cube: two corner pieces whose walls seal a cavity of exactly 8000 mm^3,
    valid, not overlapping, both removable."""
    m = trimesh.creation.box((20, 20, 20))
    m = m.subdivide().subdivide()
    p = tmp_path / "cube.stl"
    m.export(p)
    rep = _run_mold(tmp_path, p, directions=100)
    mold = rep["mold"]
    assert rep["pieces"] == 2 and rep["energy"]["hard_violations"] == 0
    assert mold["valid_pieces"] == 2 and not mold["piece_overlaps"] and mold["all_removable"]
    assert mold["cavity"]["cavity_volume"] == pytest.approx(8000.0, rel=1e-4)
    assert mold["cavity_matches_cast"] and mold["cavity"]["trapped_gaps"] == 0
    assert mold["contact_walls"]["blocking_edges"] == 0 and mold["contact_walls"]["seam_edges"] > 0
    assert sorted(mold["removal_order"]) == [0, 1]


@pytest.mark.slow
def test_bunny_mold_pieces_or_honest_report(tmp_path):
    """The open bunny (no cavity to check): every piece is reported valid or not,
    every blocked piece names what blocks it, and overlaps are listed by pair."""
    from helpers.meshes import data_path

    rep = _run_mold(tmp_path, data_path("stanford-bunny.obj"), directions=60)
    mold = rep["mold"]
    assert mold["cavity"] is None  # the bunny has holes: no closed cavity
    assert len(mold["pieces"]) == rep["pieces"]
    assert mold["valid_pieces"] == sum(p["watertight"] and p["volume"] > 0 for p in mold["pieces"])
    for p in mold["pieces"]:
        if not p["removable"]:
            assert p["blocked_by"] or p["blocked_by_cast"]
            assert p["piece"] not in mold["removal_order"]
    assert set(mold["removal_order"]) == {p["piece"] for p in mold["pieces"] if p["removable"]}
    assert mold["all_removable"] == (len(mold["removal_order"]) == rep["pieces"])
    print(
        f"bunny: {rep['pieces']} pieces, {mold['valid_pieces']} valid, removal order {mold['removal_order']}, "
        f"overlaps {mold['piece_overlaps']}, contact walls {mold['contact_walls']['width']:.4g}"
    )
    # most of the pieces are usable
    assert mold["valid_pieces"] >= rep["pieces"] - 1


def test_blocking_walls_make_pieces_blocked():
    """Walls that interlock (Eq. 4 violated) block the pieces even where sampled
    rays would miss the narrow lip."""
    from mold.pieces import contact_walls

    V, F, seg = _flat_seam()
    toward = np.array([[0.5, 0, 1.0], [-0.5, 0, 1.0]])
    toward /= np.linalg.norm(toward, axis=1, keepdims=True)
    cw = contact_walls(V, F, seg, toward, 1e-3, where_blocking="wall")
    assert cw.blocking_pairs.tolist() == [[0, 1], [1, 0]]
    sol = [sweep_solid(cw.patch_V[s], cw.patch_faces[s], toward[s], 0.5) for s in range(2)]
    rem = removal_analysis(sol, toward, None, eps=1e-4, known_blockers=cw.blocking_pairs)
    assert [r["blocked_by"] for r in rem] == [[1], [0]] and not any(r["removable"] for r in rem)
    # by default there is no wall there: line contact; the exact test finds no wall in the way
    cl = contact_walls(V, F, seg, toward, 0.3)
    assert cl.line_edges.tolist() == [1, 1] and cl.blocking_edges.tolist() == [0, 0] and len(cl.blocking_pairs) == 0
    np.testing.assert_array_equal(cl.V[len(V) :], V[[2, 7]])
    from mold.removal import blocked_by

    sl = [sweep_solid(cl.patch_V[s], cl.patch_faces[s], toward[s], 0.5) for s in range(2)]
    walls = [sweep_solid(cw.patch_V[s], cw.patch_faces[s], toward[s], 0.5) for s in range(2)]
    assert blocked_by(walls[0].V, walls[0].F, walls[1].V, walls[1].F, toward[0], 2.0).blocked
    assert not any(blocked_by(sl[a].V, sl[a].F, sl[b].V, sl[b].F, toward[a], 2.0).blocked
                   for a, b in ((0, 1), (1, 0)))


def test_mill_mode_reports_no_removal(tmp_path):
    """Milled parts are glued, not pulled apart: the report says removal does not
    apply instead of listing every part as blocked by its neighbours."""
    m = trimesh.creation.box((20, 20, 20)).subdivide()
    p = tmp_path / "cube.stl"
    m.export(p)
    rep = _run_mold(tmp_path, p, directions=60, mode="mill")
    mold = rep["mold"]
    assert mold["mode"] == "mill" and mold["all_removable"] is None and mold["removal_order"] == []
    assert all(q["removable"] is None and q["blocked_by"] == [] for q in mold["pieces"])
    assert mold["contact_walls"] is None and mold["cavity"] is None
    assert mold["valid_pieces"] == rep["pieces"]


def test_contact_walls_from_one_plan_match_fresh_builds():
    """Six pieces of a sphere along the axes: walls built at several widths
    from one wall plan equal walls built from scratch at each width, so the
    plan holds nothing that depends on the width (the widths tried share it)."""
    from mold.pieces import contact_walls, wall_plan

    m = trimesh.creation.icosphere(3, radius=1.0)
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    D = np.vstack([np.eye(3), -np.eye(3)])
    seg = np.argmax(np.asarray(m.face_normals) @ D.T, axis=1).astype(np.int64)
    plan = wall_plan(V, F, seg, D)
    widths = set()
    for w in (0.4, 0.1, 0.01):
        a, b = contact_walls(V, F, seg, D, w), contact_walls(V, F, seg, D, w, plan=plan)
        for x, y in [(a.V, b.V), (a.widths, b.widths), (a.rim, b.rim), (a.line_edges, b.line_edges),
                     (a.blocking_edges, b.blocking_edges), *zip(a.patch_V, b.patch_V, strict=True),
                     *zip(a.patch_faces, b.patch_faces, strict=True),
                     *zip(a.patch_global, b.patch_global, strict=True)]:
            np.testing.assert_array_equal(x, y)
        widths.add(float(b.widths.max()))
        assert all(solid_checks(sweep_solid(b.patch_V[s], b.patch_faces[s], D[s], 0.5))["watertight"]
                   for s in range(6))
    assert len(widths) == 3  # the widths took effect


def test_contains_is_isin():
    from mold.pieces import _contains

    rng = np.random.default_rng(3)
    keys, queries = rng.integers(0, 50, 40), rng.integers(-5, 60, 100)
    np.testing.assert_array_equal(_contains(keys, queries), np.isin(queries, keys))
    assert not _contains(np.zeros(0, np.int64), queries).any()


def test_overlap_volumes_of_boxes_and_of_the_changed_pieces_only():
    """Unit boxes shifted by 0.5 along x overlap their neighbours by half a box
    (0.5) and the boxes two apart not at all; ``only`` keeps the pairs of the
    pieces given."""
    from mold.pieces import overlap_volumes

    boxes = [trimesh.creation.box(bounds=[[0.5 * i, 0, 0], [0.5 * i + 1, 1, 1]]) for i in range(3)]
    man = [to_manifold(Solid(np.asarray(b.vertices), np.asarray(b.faces, dtype=np.int64))) for b in boxes]
    ov = overlap_volumes(man, 1e-9)
    assert [o["pieces"] for o in ov] == [[0, 1], [1, 2]]
    np.testing.assert_allclose([o["volume"] for o in ov], 0.5, rtol=1e-6)
    assert [o["pieces"] for o in overlap_volumes(man, 1e-9, only=np.array([False, False, True]))] == [[1, 2]]
    assert overlap_volumes(man, 1e-9, mold=np.array([0, 1, 2])) == []


def _bumpy_sphere_segments():
    """A bumpy closed surface in six pieces along the axes: its concave dents
    put neighbours' surfaces in the way of some rim points."""
    m = trimesh.creation.icosphere(3, radius=10.0)
    V = np.asarray(m.vertices)
    u = V / np.linalg.norm(V, axis=1, keepdims=True)
    V = V * (1.0 + 0.25 * np.sin(5 * u[:, 0]) * np.cos(4 * u[:, 1]) * np.sin(3 * u[:, 2] + 1))[:, None]
    F = np.asarray(m.faces, dtype=np.int64)
    D = np.vstack([np.eye(3), -np.eye(3)])
    N = np.asarray(trimesh.Trimesh(V, F, process=False).face_normals)
    seg = np.argmax(N @ D.T, axis=1).astype(np.int64)
    return V, F, seg, D


def _rim_clear_bruteforce(V, F, D, vertex_points, seg, tmin):
    """(k,) bool: the ray from each point along D[seg] enters no triangle beyond
    tmin (trimesh's ray engine, every hit, facing against the ray)."""
    tm = trimesh.Trimesh(V, F, process=False)
    d = D[seg]
    loc, ray, tri = tm.ray.intersects_location(vertex_points, d, multiple_hits=True)
    t = np.einsum("ij,ij->i", np.reshape(loc, (-1, 3)) - vertex_points[ray], d[ray])
    entering = np.einsum("ij,ij->i", np.asarray(tm.face_normals)[tri], d[ray]) < -0.01
    hit = np.zeros(len(vertex_points), dtype=bool)
    hit[ray[(t > tmin) & entering]] = True
    return ~hit


def test_rim_clearance_is_the_widest_width_whose_rim_rays_clear_the_cast():
    """Against trimesh's rays: at each seam vertex the widest width (of those
    given) whose rim point, and that of every smaller width, leaves the cast
    along the directions of all pieces meeting there; some vertices are capped."""
    from mold.pieces import rim_clearance, wall_plan

    V, F, seg, D = _bumpy_sphere_segments()
    plan = wall_plan(V, F, seg, D)
    widths = [2.0, 1.0, 0.5, 0.25]
    clear = rim_clearance(plan, V, F, D, widths)
    rows = np.searchsorted(plan.sv, np.r_[plan.p, plan.q])
    pair = np.unique(rows * plan.S + np.r_[plan.seg_of, plan.seg_of])
    row, s = pair // plan.S, pair % plan.S
    tmin = 1e-9 * float(np.linalg.norm(np.ptp(V, axis=0)))
    expect = np.zeros(len(plan.sv))
    ok = np.ones(len(plan.sv), dtype=bool)
    for w in sorted(widths):
        fine = _rim_clear_bruteforce(V, F, D, V[plan.sv[row]] + w * plan.wv[row], s, tmin)
        ok[row[~fine]] = False
        expect[ok] = w
    np.testing.assert_array_equal(clear, expect)
    assert 0 < (clear < max(widths)).sum() < len(clear)  # some rims are in the cast's way, most are not


@pytest.mark.slow  # 7 s: keeps the default run under 5 minutes
def test_homers_walls_no_longer_hold_a_piece_on_the_cast():
    """Homer's cast and segments as the pipeline deformed them (100 mm): one
    piece's faces all see out along its direction, but a wall rim 0.6 mm off
    the seam lay in the way of the neighbour's rising surface, so the cast
    blocked the piece. Narrowed walls free it: no piece is blocked by the
    cast, and every rim of positive width clears it (trimesh's rays)."""
    import os

    from mold.assembly import AssemblyOptions, build_assembly

    z = np.load(os.path.join(os.path.dirname(__file__), "..", "data", "homer-cast-segments.npz"))
    V, F = z["V"], z["F"].astype(np.int64)
    seg, D = z["segment_of_face"].astype(np.int64), z["directions"]
    asm = build_assembly(V, F, seg, D, AssemblyOptions(kind="mold", wall=float(z["wall"])), cast_closed=True)
    assert [r["piece"] for r in asm.removal if r["blocked_by_cast"]] == []
    w = asm.walls
    tmin = 1e-9 * float(np.linalg.norm(np.ptp(V, axis=0)))
    for s in range(len(D)):
        g = w.patch_global[s]
        wide = (g >= len(V)) & (np.r_[np.zeros(len(V)), w.widths][g] > 0)
        if wide.any():
            assert _rim_clear_bruteforce(V, F, D, w.patch_V[s][wide], np.full(int(wide.sum()), s), tmin).all()
    # every seam edge left without a wall (at both ends) is counted as line contact, on both sides
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    fe = np.tile(np.arange(len(F)), 3)
    _, inv = np.unique(E, axis=0, return_inverse=True)
    first = np.full(inv.max() + 1, -1)
    first[inv[::-1]] = fe[::-1]
    twin = first[inv] != fe
    ea, eb = E[twin], (seg[first[inv]][twin], seg[fe[twin]])
    on_seam = eb[0] != eb[1]
    width = np.r_[np.zeros(len(V)), w.widths][w.rim[ea[on_seam]]]
    bare = (width == 0).all(1)
    assert bare.sum() > 0 and w.line_edges.sum() == 2 * bare.sum()
