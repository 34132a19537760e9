"""Build volume C4 (Sec. 4.2): face sets trimmed to the box placement keeping the most area."""

import json

import numpy as np
import pytest
import trimesh
from helpers.meshes import data_path, grid_faces

from pipeline.meshio import load_mesh
from pipeline.params import JobParams
from pipeline.run import run_pipeline
from segment.buildvolume import BuildBox, _best_window, frame, trim_face_set
from segment.geometry import face_normals_areas


def test_summed_area_window_finds_the_densest_box():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 10, size=(4000, 3))
    w = np.ones(len(pts))
    w[(np.abs(pts - [7, 2, 5]) < 1).all(1)] = 50.0  # a heavy 2x2x2 cube around (7, 2, 5)
    lo, area = _best_window(pts, w, np.array([2.0, 2, 2]), 0.5)
    np.testing.assert_allclose(lo, [6, 1, 4], atol=0.5)
    inside = (pts >= lo).all(1) & (pts < lo + 2).all(1)
    assert area == w[inside].sum()


def test_trim_a_long_strip_keeps_one_box_worth():
    nu, nv = 60, 20
    x, y = np.meshgrid(np.linspace(0, 3, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    F = grid_faces(nu + 1, nv + 1)
    _, A = face_normals_areas(V, F)
    faces = np.arange(len(F))
    d = np.array([0.0, 0, 1])
    R = frame(V[F].mean(1), A, d)
    assert abs(R[0] @ [1, 0, 0]) > 0.99  # the principal direction is the strip's length
    keep, Rk = trim_face_set(V, F, faces, d, BuildBox(1.2, 1.2, 0.5), A)
    C = V[F[keep]]
    ext = np.ptp(C.reshape(-1, 3) @ Rk.T, axis=0)
    assert np.all(ext[:2] <= 1.2 + 1e-9)
    assert A[keep].sum() > 0.9 * 1.2 * 1.0  # nearly a full 1.2 x 1 window of the strip
    full, _ = trim_face_set(V, F, faces, d, BuildBox(3.5, 1.5, 0.5), A)
    np.testing.assert_array_equal(full, faces)  # fits: untouched


@pytest.mark.slow  # 6-8 s
def test_every_piece_fits_the_build_volume(tmp_path):
    m0 = trimesh.load(data_path("spot.obj"), process=False)
    big = trimesh.Trimesh(np.asarray(m0.vertices) * 100.0, m0.faces).export(file_type="stl")  # ~ 94 x 169 x 172 mm
    mesh = load_mesh(big)
    box = (80.0, 80.0, 80.0)
    assert (np.ptp(mesh.V, axis=0) > box[0]).any()
    res = run_pipeline(
        mesh,
        JobParams(direction_budget=40, restarts=1, build_volume=box, wall_thickness=5.0),
        str(tmp_path),
        until="mold",
    )
    man = json.loads((tmp_path / "mill" / "manifest.json").read_text())
    pieces = man["pieces"] if isinstance(man, dict) else man
    assert len(pieces) == res.report["pieces"] >= 3
    for p in pieces:
        sx, sy, sz = p["stock_size"]
        assert all(a <= b + 1e-6 for a, b in zip(sorted([sx, sy]), sorted(box[:2]), strict=False)), p
        assert sz <= box[2] + 1e-6, p
    print("pieces in an 80 mm box:", len(pieces), [np.round(p["stock_size"], 1).tolist() for p in pieces])


@pytest.mark.slow  # 7 s: keeps the default run under 5 minutes
def test_pieces_over_the_build_volume_are_named_by_the_verdict(tmp_path):
    """The box is checked on the exported pieces (deformation moves segments after
    trimming): exactly the pieces whose mill stock exceeds it are named."""
    from mold.certify import check_build_volume

    reasons, _ = check_build_volume(np.array([[0.5, 0.6, 0.3], [0.59, 0.49, 0.317], [0.7, 0.1, 0.1]]),
                                    (0.6, 0.5, 0.3), 1e-9)
    assert [r.where["piece"] for r in reasons] == [1, 2]  # 0.317 over 0.3; 0.7 across over 0.6
    mesh = load_mesh(data_path("spot.obj"))
    box = (0.9, 0.9, 0.5)
    res = run_pipeline(mesh, JobParams(mode="mill", direction_budget=40, restarts=1, build_volume=box),
                       str(tmp_path), until="mold")
    man = json.loads((tmp_path / "mill" / "manifest.json").read_text())["pieces"]
    over = {p["piece"] for p in man
            if sorted(p["stock_size"][:2])[0] > sorted(box[:2])[0] + 1e-6
            or sorted(p["stock_size"][:2])[1] > sorted(box[:2])[1] + 1e-6 or p["stock_size"][2] > box[2] + 1e-6}
    named = {r["where"]["piece"] for r in res.report["verdict"]["reasons"] if r["check"] == "build_volume"}
    assert named == over
    assert res.report["verdict"]["measured"]["build_volume"]["box"] == list(box)
