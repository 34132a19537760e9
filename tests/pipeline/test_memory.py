import numpy as np
import pytest
import trimesh

from pipeline.memory import (
    MemoryBudgetExceeded,
    check_budget,
    estimate_after_facesets,
    estimate_before_facesets,
)
from pipeline.meshio import clean_mesh
from pipeline.params import JobParams


def _sphere():
    s = trimesh.creation.icosphere(3, radius=10.0)
    return clean_mesh(np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64))


def _spot():
    from helpers.meshes import data_path

    from pipeline.meshio import load_mesh

    return load_mesh(data_path("spot.obj"))


def test_estimates_grow_with_faces_directions_and_workers():
    base = estimate_before_facesets(10_000, 100, 2).bytes
    assert estimate_before_facesets(20_000, 100, 2).bytes > base
    assert estimate_before_facesets(10_000, 200, 2).bytes > base
    assert estimate_before_facesets(10_000, 100, 4).bytes > base
    assert estimate_before_facesets(10_000, 100, 2, facesets_only=True).bytes <= base
    # m D / 2 memberships predicted: the same number gives the same later-stage estimate
    assert estimate_after_facesets(10_000, 500_000, 2).bytes <= base


def test_an_estimate_over_the_budget_is_refused_naming_both():
    est = estimate_before_facesets(400_000, 600, 2)
    check_budget(est, 0)  # no budget
    check_budget(est, est.bytes)  # exactly fits
    with pytest.raises(MemoryBudgetExceeded) as exc:
        check_budget(est, est.bytes - 1)
    assert isinstance(exc.value, ValueError)
    msg = str(exc.value)
    assert "400,000 faces x 600 directions" in msg and "memory budget of" in msg
    assert f"{est.bytes / 2**30:.3g} GiB" in msg


def test_a_sphere_has_about_half_of_its_face_direction_pairs_as_memberships(tmp_path):
    from pipeline.run import run_pipeline

    mesh = _sphere()
    res = run_pipeline(mesh, JobParams(direction_budget=60, restarts=1), str(tmp_path), until="facesets")
    nnz = len(res.facesets.facesets.members)
    assert res.facesets.facesets.members.dtype == np.int32
    pairs = len(mesh.F) * len(res.facesets.facesets.sampled)
    assert nnz == pairs // 2  # each face faces one of d, -d: what the estimate before the face sets assumes
    assert res.report["memory"]["estimate_bytes"] == estimate_after_facesets(len(mesh.F), nnz, 2).bytes


def test_a_job_is_refused_once_its_face_sets_tell_it_does_not_fit(tmp_path, monkeypatch):
    import pipeline.run as run

    mesh = _spot()  # not convex: the relaxation adds memberships beyond m D / 2
    params = JobParams(direction_budget=60, restarts=1)
    m = len(mesh.F)
    with pytest.raises(MemoryBudgetExceeded, match="faces x 60 directions"):  # refused before any work
        run.run_pipeline(mesh, params, str(tmp_path / "a"), memory_budget=1 << 20)
    assert not (tmp_path / "a").exists()

    built = []
    monkeypatch.setattr(run, "_segment", lambda *a, **k: built.append(1))
    fs = run.run_pipeline(mesh, params, str(tmp_path / "b"), until="facesets").facesets.facesets
    # a mold run of spot's size has removal rounds: both estimates count them
    after = estimate_after_facesets(m, len(fs.members), 2, rounds=True).bytes
    before = estimate_before_facesets(m, 60, 2, rounds=True).bytes
    assert before < after
    with pytest.raises(MemoryBudgetExceeded, match="face-set memberships"):
        run.run_pipeline(mesh, params, str(tmp_path / "c"), memory_budget=(before + after) // 2)
    assert built == []  # the segmentation problem was never built


def test_removal_rounds_count_a_second_labeling():
    """A mold run small enough for removal rounds holds a second labeling
    problem: its estimate grows by ROUND_BYTES_PER_MEMBERSHIP per membership;
    mill and print runs, runs without rounds, runs that stop before the mold
    and meshes above ROUND_MAX_FACES have no rounds."""
    from pipeline.memory import ROUND_BYTES_PER_MEMBERSHIP
    from pipeline.run import ROUND_MAX_FACES, runs_removal_rounds

    mold = JobParams()
    assert runs_removal_rounds(50_000, mold) and runs_removal_rounds(ROUND_MAX_FACES, mold)
    assert not runs_removal_rounds(ROUND_MAX_FACES + 1, mold)
    assert not runs_removal_rounds(50_000, mold, until="deform")
    assert not runs_removal_rounds(50_000, JobParams(removal_rounds=0))
    assert not runs_removal_rounds(50_000, JobParams(mode="mill"))
    assert not runs_removal_rounds(50_000, JobParams(mode="print"))
    one = estimate_after_facesets(50_000, 10_000_000, 3).bytes
    assert estimate_after_facesets(50_000, 10_000_000, 3, rounds=True).bytes - one == int(
        ROUND_BYTES_PER_MEMBERSHIP * 10_000_000)
    assert estimate_before_facesets(50_000, 600, 3, rounds=True).bytes > estimate_before_facesets(50_000, 600, 3).bytes
