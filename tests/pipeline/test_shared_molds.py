"""Shared meshes that make molds with default parameters, checked from the
outputs (pieces as written, surfaces as written), not from the report."""

import json

import numpy as np
import pytest
import trimesh
from helpers.meshes import data_path, written_pieces

from mold.pieces import to_manifold
from pipeline.meshio import load_mesh
from pipeline.params import JobParams
from pipeline.run import run_pipeline


def _two_sided_deviation(mesh, out) -> float:
    """Largest distance between the input and the written cast, both ways
    (vertices and 20,000 samples each), over the input's bbox diagonal."""
    cast = trimesh.load(out / "deformed.ply", process=False)
    src = trimesh.Trimesh(mesh.V, mesh.F, process=False)
    rng = np.random.default_rng(0)
    worst = 0.0
    for a, b in ((src, cast), (cast, src)):
        pts = np.concatenate([a.vertices, trimesh.sample.sample_surface(a, 20000, seed=rng)[0]])
        worst = max(worst, float(trimesh.proximity.closest_point(b, pts)[1].max()))
    return worst / float(np.linalg.norm(np.ptp(mesh.V, axis=0)))


def _check_outputs(mesh, out, rep):
    """The verdict's claims, checked from the files: every piece closed, no two
    overlapping, the cast within 1% of the input both ways."""
    man = [to_manifold(p) for p in written_pieces(out)]  # each checked closed and outward
    assert len(man) == rep["pieces"] >= 2
    diag = float(np.linalg.norm(np.ptp(mesh.V, axis=0)))
    for i in range(len(man)):
        for j in range(i + 1, len(man)):
            assert (man[i] ^ man[j]).volume() <= 1e-9 * diag**3
    assert _two_sided_deviation(mesh, out) <= 0.01


@pytest.mark.slow
@pytest.mark.parametrize("name", ["spot.obj", "fandisk.obj"])
def test_default_run_gives_a_mold(tmp_path, name):
    mesh = load_mesh(data_path(name))
    out = tmp_path / "out"
    res = run_pipeline(mesh, JobParams(), str(out))
    rep = json.loads((out / "report.json").read_text())
    assert rep["verdict"]["manufacturable"] is True, rep["verdict"]["reasons"]
    _check_outputs(mesh, out, rep)
    assert res.verdict is not None and res.verdict.manufacturable


@pytest.mark.slow
def test_spots_flanges_that_would_open_its_cavity_are_taken_back(tmp_path):
    """At 100 mm two of spot's flanges join the cavity to the outside (a lug
    trimmed by the cast); they are taken back, the others stay, and the mold
    with its channels plugged seals the cast."""
    mesh = load_mesh(data_path("spot.obj"))
    out = tmp_path / "out"
    run_pipeline(mesh, JobParams(target_size=100.0), str(out))
    rep = json.loads((out / "report.json").read_text())
    assert rep["verdict"]["manufacturable"] is True, rep["verdict"]["reasons"]
    fa = rep["fasteners"]
    assert any(t["reason"] == "it opened the cavity" for t in fa["taken_back"]), fa["taken_back"]
    assert len(fa["flanges"]) >= 1
    cav = rep["verdict"]["measured"]["pieces"]["cavity"]
    assert cav["relative_difference"] <= 1e-4, cav
    _check_outputs(load_mesh(str(out / "mesh.ply")), out, rep)


@pytest.mark.slow
def test_a_removal_round_frees_the_rocker_arms_bore(tmp_path):
    """The first labeling of the rocker arm leaves a piece inside its bore that
    the cast blocks (its faces' rays along its direction hit the bore's far
    side). A removal round takes those faces out of every direction they
    cannot leave along and relabels: the report shows the round, the result
    kept is the relabeled one, and it is a mold."""
    mesh = load_mesh(data_path("rocker-arm.obj"))
    out = tmp_path / "out"
    run_pipeline(mesh, JobParams(), str(out))
    rep = json.loads((out / "report.json").read_text())
    rr = rep["removal_repair"]
    assert rr["history"][0]["blocked_by_cast"], rr
    assert rr["rounds"] >= 1 and rr["kept"] >= 1, rr
    assert rr["history"][rr["kept"]]["failures"] < rr["history"][0]["failures"]
    assert rep["verdict"]["manufacturable"] is True, rep["verdict"]["reasons"]
    _check_outputs(mesh, out, rep)
    # its one-triangle shell buffers went to a neighbour, and no piece of the
    # written cast is smaller than (2% of the diagonal)^2
    pm = rep["piece_merges"]
    assert len(pm["small"]) >= 1 and pm["trials"][0]["kept"] and pm["trials"][0]["failed_checks"] == {}, pm
    assert pm["pieces_after"] == rep["pieces"] < pm["pieces_before"]
    cast = trimesh.load(out / "deformed.ply", process=False)
    sof = np.asarray(json.loads((out / "deformed_labels.json").read_text())["segment_of_face"])
    area = np.bincount(sof, weights=cast.area_faces)
    assert len(area) == rep["pieces"]
    assert area.min() >= (0.02 * np.linalg.norm(np.ptp(mesh.V, axis=0))) ** 2


@pytest.mark.slow
def test_a_local_round_frees_the_bunnys_last_stuck_piece(tmp_path):
    """At 100 mm the bunny's first labeling leaves pieces stuck on the cast; the
    global round frees them but one, whose faces see the ear along its
    direction. The second round, local, relabels around that piece only:
    the report shows both rounds, the last one is kept, and it is a mold."""
    mesh = load_mesh(data_path("stanford-bunny.obj"))
    out = tmp_path / "out"
    run_pipeline(mesh, JobParams(target_size=100.0), str(out))
    rep = json.loads((out / "report.json").read_text())
    rr = rep["removal_repair"]
    h = rr["history"]
    assert len(h) == 3 and h[1]["blocked_by_cast"] and h[1]["frozen"] > 0, rr  # round 2 started from h[1]
    assert rr["kept"] == 2 and h[2]["failures"] == 0 < h[1]["failures"] < h[0]["failures"], rr
    assert rep["verdict"]["manufacturable"] is True, rep["verdict"]["reasons"]
    _check_outputs(load_mesh(str(out / "mesh.ply")), out, rep)


@pytest.mark.slow
def test_repair_rounds_bring_the_cows_cast_within_the_tolerance(tmp_path):
    """At 100 mm the cow's first deformation leaves faces of its head farther
    than 1% of the diagonal from the input, in segments that stay folded.
    The default repair rounds take those islands out and relabel: the report
    shows the rounds, the written cast is within the tolerance of the input
    (measured from the files) and the verdict names no segment that fails
    C1/C2 (the mold itself is still not manufacturable, issue 18). Rebuilt
    from the written cast, its pieces with the default mixed backs are
    blocked less often than with flat backs only."""
    mesh = load_mesh(data_path("cow.obj"))
    out = tmp_path / "out"
    run_pipeline(mesh, JobParams(target_size=100.0), str(out))
    rep = json.loads((out / "report.json").read_text())
    h = rep["repair"]["history"]
    assert rep["repair"]["rounds"] >= 1 and h[0]["far_faces"] > 0 and h[0]["dropped"] > 0, rep["repair"]
    assert _two_sided_deviation(load_mesh(str(out / "mesh.ply")), out) <= 0.01
    checks = {r["check"] for r in rep["verdict"]["reasons"]}
    assert not checks & {"c1", "c2", "deviation"}, checks
    # its pieces, rebuilt from the written cast: the default mixed backs free
    # pieces that flat backs alone leave blocked, and a shell-back piece
    # reaches no farther than the wall beyond its own patch
    from mold.assembly import AssemblyOptions, build_assembly

    lab = json.loads((out / "deformed_labels.json").read_text())
    sof = np.asarray(lab["segment_of_face"])
    D = np.array([s["direction"] for s in lab["segments"]])
    cast = trimesh.load(out / "deformed.ply", process=False)
    V, F = np.asarray(cast.vertices), np.asarray(cast.faces, dtype=np.int64)
    wall = rep["mold"]["wall_thickness"]
    built = {b: build_assembly(V, F, sof, D, AssemblyOptions("mold", wall, back=b), True) for b in ("plane", "mixed")}
    stuck = {b: sum(not r["removable"] for r in a.removal) for b, a in built.items()}
    assert built["mixed"].shell_backs and stuck["mixed"] < stuck["plane"], stuck
    assert len(built["mixed"].overlaps) <= len(built["plane"].overlaps)
    mixed = built["mixed"]
    assert mixed.walls is not None
    for s in mixed.shell_backs:  # its patch with the contact walls, swept by the wall
        reach, patch = mixed.solids[s].V @ D[s], mixed.walls.patch_V[s] @ D[s]
        assert reach.max() <= patch.max() + wall * (1 + 1e-9) + 1e-9
