"""viewer.bin / viewer.json: the arrays round-trip exactly and the deviation is the
per-vertex displacement over the bounding-box diagonal; the viewer routes serve
the page with a CSP that admits the import map, and the vendored three.js."""

import base64
import hashlib
import re

import numpy as np
from fastapi.testclient import TestClient

from pipeline.viewerdata import read_viewer_data, write_viewer_data


def _cube():
    V = np.array([[x, y, z] for x in (0, 2) for y in (0, 2) for z in (0, 2)], dtype=np.float64)
    import trimesh

    F = trimesh.convex.convex_hull(V).faces.astype(np.int64)
    return V, F


def test_round_trip_and_deviation(tmp_path):
    V, F = _cube()
    seg = (np.arange(len(F)) % 3).astype(np.int64)
    D = np.eye(3)
    colors = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], dtype=np.uint8)
    Vd = V.copy()
    Vd[7] += [0.3, 0.4, 0.0]  # moved by exactly 0.5
    Fd = F[1:]  # remeshing dropped a face
    no_seam = np.zeros(len(F), dtype=bool)
    no_seam[[2, 5]] = True
    index = write_viewer_data(str(tmp_path), V, F, seg, D, colors, "mm", 1e-3, Vd, Fd, seg[1:], no_seam=no_seam)
    idx, a = read_viewer_data(str(tmp_path))
    assert idx == index
    np.testing.assert_array_equal(a["F"], F)
    np.testing.assert_array_equal(a["segment"], seg)
    np.testing.assert_allclose(a["V"], V)
    np.testing.assert_array_equal(a["F_deformed"], Fd)
    diag = np.sqrt(12.0)  # the 2-unit cube's diagonal
    assert idx["diagonal"] == np.float64(diag)
    expect = np.zeros(8)
    expect[7] = 0.5 / diag
    np.testing.assert_allclose(a["deviation"], expect, rtol=1e-6)
    assert abs(idx["max_deviation"] - 0.5 / diag) < 1e-12
    np.testing.assert_array_equal(a["no_seam"], [2, 5])
    assert len(a["no_deform"]) == 0
    assert [s["color"] for s in idx["segments"]] == colors.tolist()
    # every array starts 4-byte aligned (typed arrays in the browser need it)
    assert all(spec["offset"] % 4 == 0 for spec in idx["arrays"].values())


def test_without_deformation(tmp_path):
    V, F = _cube()
    write_viewer_data(str(tmp_path), V, F, np.zeros(len(F), np.int64), np.eye(3)[:1],
                      np.array([[1, 2, 3]], np.uint8), "in", 0.0254)
    idx, a = read_viewer_data(str(tmp_path))
    assert "V_deformed" not in a and "deviation" not in a and idx["max_deviation"] == 0.0
    assert idx["unit_to_m"] == 0.0254


def test_viewer_routes(tmp_path):
    from app.api import create_app
    from app.settings import Settings

    app = create_app(Settings(data_dir=str(tmp_path / "d"), workers=0, auth=True))
    with TestClient(app) as c:
        r = c.get("/viewer/jobs/job_123")
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
        csp = r.headers["content-security-policy"]
        importmap = re.search(rb'<script type="importmap">(.*?)</script>', r.content, re.S).group(1)
        digest = base64.b64encode(hashlib.sha256(importmap).digest()).decode()
        assert f"'sha256-{digest}'" in csp and "'unsafe-inline'" not in csp.split("script-src")[1].split(";")[0]
        assert c.get("/viewer/").status_code == 200
        assert c.get("/viewer/config.json").json()["auth"] is True
        js = c.get("/viewer/static/vendor/three/three.module.js")
        assert js.status_code == 200 and "javascript" in js.headers["content-type"]
        assert "REVISION = '187'" in c.get("/viewer/static/vendor/three/three.core.js").text
        assert c.get("/viewer/static/viewer.js").status_code == 200
        # the page is not part of the API's contract
        assert not any(p.startswith("/viewer") for p in app.openapi()["paths"])


def test_the_viewer_takes_the_up_axis_of_the_input_format():
    from pipeline.export import input_up_axis

    assert [input_up_axis(f) for f in ("glb", "gltf", "stl", "3mf", "obj", "ply")] == ["y", "y", "z", "z", "z", "z"]
