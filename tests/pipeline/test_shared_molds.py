"""Shared meshes that make molds with default parameters, checked from the
outputs (pieces as written, surfaces as written), not from the report."""

import json

import numpy as np
import pytest
import trimesh
from helpers.meshes import data_path

from mold.pieces import Solid, to_manifold
from pipeline.meshio import load_mesh
from pipeline.params import JobParams
from pipeline.run import run_pipeline


@pytest.mark.slow
@pytest.mark.parametrize("name", ["spot.obj", "fandisk.obj"])
def test_default_run_gives_a_mold(tmp_path, name):
    mesh = load_mesh(data_path(name))
    out = tmp_path / "out"
    res = run_pipeline(mesh, JobParams(), str(out))
    rep = json.loads((out / "report.json").read_text())
    assert rep["verdict"]["manufacturable"] is True, rep["verdict"]["reasons"]
    # from the files: every piece closed, no two overlapping, the cast within 1% of the input
    pieces = [trimesh.load(p, process=False) for p in sorted((out / "pieces").glob("piece_*.stl"))]
    assert len(pieces) == rep["pieces"] >= 2
    man = []
    for p in pieces:
        p.merge_vertices()
        assert p.is_watertight and p.volume > 0
        man.append(to_manifold(Solid(np.asarray(p.vertices), np.asarray(p.faces, dtype=np.int64))))
    diag = float(np.linalg.norm(np.ptp(mesh.V, axis=0)))
    for i in range(len(man)):
        for j in range(i + 1, len(man)):
            assert (man[i] ^ man[j]).volume() <= 1e-9 * diag**3
    cast = trimesh.load(out / "deformed.ply", process=False)
    src = trimesh.Trimesh(mesh.V, mesh.F, process=False)
    rng = np.random.default_rng(0)
    for a, b in ((src, cast), (cast, src)):
        pts = np.concatenate([a.vertices, trimesh.sample.sample_surface(a, 20000, seed=rng)[0]])
        _, dist, _ = trimesh.proximity.closest_point(b, pts)
        assert dist.max() <= 0.01 * diag
    assert res.verdict is not None and res.verdict.manufacturable
