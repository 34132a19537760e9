"""User constraints (Sec. 5.3): no-seam and no-deformation regions, feasibility, re-runs."""

import json

import numpy as np
import pytest
from helpers.meshes import data_path

from app.cli import main
from pipeline.meshio import load_mesh
from pipeline.params import JobParams
from pipeline.run import run_pipeline
from segment.constraints import InfeasibleConstraints, Stroke, stroke_faces
from segment.geometry import face_graph, face_normals_areas

FAST = {"directions": 40, "restarts": 1, "max_sweeps": 4, "arap_iterations": 10}


def _touching_seams(F, seg_of_face, region):
    g = face_graph(F)
    seam = seg_of_face[g.dual_i] != seg_of_face[g.dual_j]
    return int((seam & (region[g.dual_i] | region[g.dual_j])).sum())


def _stroke_at_extreme(mesh, axis, radius_frac=0.08):
    """A one-point stroke at the vertex with the smallest coordinate along ``axis``."""
    V = mesh.V
    i = int(np.argmin(V[:, axis]))
    r = radius_frac * float(np.linalg.norm(V.max(0) - V.min(0)))
    return {"points": [V[i].tolist()], "radius": r}


def test_stroke_selection_euclidean_and_geodesic():
    import trimesh

    s = trimesh.creation.icosphere(4)
    V, F = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    p = np.array([0.0, 0.0, 1.0])
    eu = stroke_faces(V, F, Stroke(p[None], 0.3))
    C = V[F].mean(1)
    np.testing.assert_array_equal(eu, np.linalg.norm(C - p, axis=1) <= 0.3)
    geo = stroke_faces(V, F, Stroke(p[None], 0.3, "geodesic"))
    # on the unit sphere edge-path distance >= chord: the geodesic cap lies inside the
    # Euclidean one grown by one edge length, and holds fewer faces
    h = float(np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1).max())
    assert geo.any() and geo.sum() <= eu.sum()
    assert np.all(np.linalg.norm(C[geo] - p, axis=1) <= 0.3 + h)
    # a two-point stroke covers the segment between its points
    a, b = np.array([1.0, 0, 0]), np.array([np.cos(0.4), np.sin(0.4), 0])
    line = stroke_faces(V, F, Stroke(np.stack([a, b]), 0.05))
    mid = np.array([np.cos(0.2), np.sin(0.2), 0])
    assert line[np.argmin(np.linalg.norm(C - mid, axis=1))]
    assert not stroke_faces(V, F, Stroke(np.stack([a, a]), 0.05))[np.argmin(np.linalg.norm(C - mid, axis=1))]


def test_no_seam_region_is_not_touched(tmp_path):
    mesh = load_mesh(data_path("spot.obj"))
    region = _stroke_at_extreme(mesh, 2)  # spot's snout end
    params = JobParams(**FAST, no_seam=[{"name": "snout", "strokes": [region]}])
    free = run_pipeline(mesh, JobParams(**FAST), str(tmp_path / "free"), until="segment")
    res = run_pipeline(mesh, params, str(tmp_path / "c"), until="segment")
    mask = stroke_faces(mesh.V, mesh.F, Stroke(np.array(region["points"]), region["radius"]))
    assert mask.sum() > 20
    print(
        "seams touching the region: free",
        _touching_seams(mesh.F, free.segmentation.segmentation.segment_of_face, mask),
        "constrained",
        _touching_seams(mesh.F, res.segmentation.segmentation.segment_of_face, mask),
    )
    assert _touching_seams(mesh.F, res.segmentation.segmentation.segment_of_face, mask) == 0
    assert res.report["constraints"]["no_seam_faces"] == int(mask.sum())


@pytest.mark.slow
def test_no_seam_region_on_bunny_face(tmp_path):
    mesh = load_mesh(data_path("stanford-bunny.obj"))
    region = _stroke_at_extreme(mesh, 0, 0.06)  # the bunny's face looks along -x
    res = run_pipeline(mesh, JobParams(**FAST, no_seam=[{"strokes": [region]}]), str(tmp_path), until="segment")
    mask = stroke_faces(mesh.V, mesh.F, Stroke(np.array(region["points"]), region["radius"]))
    assert mask.sum() > 100
    assert _touching_seams(mesh.F, res.segmentation.segmentation.segment_of_face, mask) == 0


def test_no_deformation_region_stays_put(tmp_path):
    mesh = load_mesh(data_path("spot.obj"))
    region = _stroke_at_extreme(mesh, 1, 0.1)  # bottom of the feet... whichever part is lowest in y
    params = JobParams(**FAST, no_deform=[{"strokes": [region]}])
    res = run_pipeline(mesh, params, str(tmp_path), until="deform")
    mask = stroke_faces(mesh.V, mesh.F, Stroke(np.array(region["points"]), region["radius"]))
    verts = np.unique(mesh.F[mask])
    Vd = res.deformation.deformation.V  # unit cube, same vertex order as the input
    np.testing.assert_array_equal(Vd[verts], mesh.V_unit[verts])
    seg = res.segmentation.segmentation
    N, _ = face_normals_areas(mesh.V_unit, mesh.F)
    d = seg.segment_directions[seg.segment_of_face[mask]]
    assert np.all(np.einsum("ij,ij->i", N[mask], d) >= -1e-9)
    # and those faces are not occluded in their label's face set either
    from segment.energy import EnergyOptions, SegmentationProblem

    p = SegmentationProblem(mesh.V_unit, mesh.F, face_graph(mesh.F), res.facesets.facesets, EnergyOptions())
    member, marked = p.lookup(np.flatnonzero(mask), seg.labels[mask])
    assert member.all() and not marked.any()


def test_infeasible_no_seam_refused_before_segmentation(tmp_path, capsys):
    mesh = load_mesh(data_path("spot.obj"))
    everything = {"name": "whole cow", "faces": list(range(len(mesh.F)))}
    with pytest.raises(InfeasibleConstraints, match="no-seam region whole cow"):
        run_pipeline(mesh, JobParams(**FAST, no_seam=[everything]), str(tmp_path / "a"), until="segment")
    assert not (tmp_path / "a" / "labels.json").exists()  # refused before the optimizer ran
    pj = tmp_path / "p.json"
    pj.write_text(json.dumps({**FAST, "no_seam": [everything]}))
    rc = main(["segment", data_path("spot.obj"), "--out", str(tmp_path / "b"), "--params", str(pj), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "not a height field for any sampled direction" in err[0]


def test_bad_regions_refused_before_any_work(tmp_path):
    mesh = load_mesh(data_path("spot.obj"))
    with pytest.raises(ValueError, match=r"face index 999999 is out of range \[0, 5855\]"):
        run_pipeline(mesh, JobParams(**FAST, no_deform=[{"faces": [1, 999999]}]), str(tmp_path / "x"))
    with pytest.raises(ValueError, match="selects no face"):
        run_pipeline(
            mesh,
            JobParams(**FAST, no_seam=[{"strokes": [{"points": [[50, 50, 50]], "radius": 0.01}]}]),
            str(tmp_path / "y"),
        )
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
    with pytest.raises(ValueError):
        JobParams(no_seam=[{"strokes": [{"points": [[0, 0, 0]], "radius": -1}]}])


def test_rerun_from_previous_labeling_with_new_constraint(tmp_path):
    mesh = load_mesh(data_path("spot.obj"))
    first = run_pipeline(mesh, JobParams(**FAST), str(tmp_path / "one"), until="segment")
    seg0 = first.segmentation.segmentation.segment_of_face
    g = face_graph(mesh.F)
    # put a no-seam stroke right on a seam of the first result
    seam = np.flatnonzero(seg0[g.dual_i] != seg0[g.dual_j])
    f = int(g.dual_i[seam[len(seam) // 2]])
    stroke = {"points": [mesh.V[mesh.F[f]].mean(0).tolist()], "radius": 0.05 * float(np.ptp(mesh.V, axis=0).max())}
    second = run_pipeline(
        mesh,
        JobParams(**FAST, no_seam=[{"strokes": [stroke]}]),
        str(tmp_path / "two"),
        until="segment",
        previous_dir=str(tmp_path / "one"),
    )
    mask = stroke_faces(mesh.V, mesh.F, Stroke(np.array(stroke["points"]), stroke["radius"]))
    assert second.report["constraints"]["started_from_previous"]
    assert _touching_seams(mesh.F, seg0, mask) > 0
    assert _touching_seams(mesh.F, second.segmentation.segmentation.segment_of_face, mask) == 0


def test_seed_no_seam_moves_the_seam_off_the_region():
    """On a sphere split by a seam, a patch painted across the seam ends up inside one
    label with its one-ring, every face still in a face set of its label."""
    import trimesh

    from segment.constraints import seed_no_seam
    from segment.directions import DirectionOptions
    from segment.energy import EnergyOptions, SegmentationProblem
    from segment.facesets import FaceSetOptions, compute_face_sets

    s = trimesh.creation.icosphere(3)
    V, F = (np.asarray(s.vertices) + 1) / 2, np.asarray(s.faces, dtype=np.int64)
    fs = compute_face_sets(
        V, F, FaceSetOptions(sampling=DirectionOptions(budget=30), workers=1), rng=np.random.default_rng(0)
    )
    g = face_graph(F)
    C = V[F].mean(1) - 0.5
    # two labels: the ones whose directions are closest to +z and -z, split at the equator
    up, down = int(np.argmax(fs.label_directions[:, 2])), int(np.argmin(fs.label_directions[:, 2]))
    region = np.linalg.norm(C - np.array([0.5, 0, 0]), axis=1) < 0.15  # across the equator
    prob = SegmentationProblem(V, F, g, fs, EnergyOptions(), no_seam=region)
    labels = np.where(C[:, 2] >= 0, up, down)
    member, _ = prob.lookup(np.arange(len(F)), labels)
    labels[~member] = prob.face_labels[prob.face_indptr[:-1][~member]]  # any valid label where the split is not
    assert _touching_seams(F, labels, region) > 0
    seeded = seed_no_seam(prob, labels)
    assert _touching_seams(F, seeded, region) == 0
    member, _ = prob.lookup(np.arange(len(F)), seeded)
    assert member.all()
    # only the region and its one-ring changed
    ring = region.copy()
    t = region[g.dual_i] | region[g.dual_j]
    ring[g.dual_i[t]] = ring[g.dual_j[t]] = True
    assert not (seeded != labels)[~ring].any()
    # no region: the labeling is returned as it is
    assert seed_no_seam(SegmentationProblem(V, F, g, fs, EnergyOptions()), labels) is labels
