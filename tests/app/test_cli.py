import json
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers.meshes import data_path

from app.cli import main


def test_facesets_cli_outputs(tmp_path, capsys):
    out = tmp_path / "fs"
    rc = main(
        [
            "facesets",
            data_path("spot.obj"),
            "--out",
            str(out),
            "--directions",
            "30",
            "--gamma",
            "0.05",
            "--seed",
            "3",
            "--quiet",
        ]
    )
    assert rc == 0
    z = np.load(out / "facesets.npz")
    L = len(z["directions"])
    assert z["members_indptr"].shape == (L + 1,) and z["marked"].shape == z["members"].shape
    np.testing.assert_allclose(np.linalg.norm(z["directions"], axis=1), 1.0)
    for j in range(L):
        f = z["members"][z["members_indptr"][j] : z["members_indptr"][j + 1]]
        assert np.all(np.diff(f) > 0)
    summary = json.loads((out / "facesets.json").read_text())
    assert summary["face_sets"] == L and summary["directions_sampled"] == 30
    assert os.path.getsize(out / "mesh.ply") > 0


def test_run_cli_sphere(tmp_path):
    import trimesh

    p = tmp_path / "sphere.stl"
    trimesh.creation.icosphere(3, radius=20.0).export(p)
    out = tmp_path / "run"
    rc = main(["run", str(p), "--out", str(out), "--directions", "60", "--restarts", "2", "--quiet"])
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["pieces"] == 2 and rep["energy"]["hard_violations"] == 0
    ex = rep["expansion"]  # a small problem: flat, every restart a full (refined) run
    assert len(ex["restarts"]) == 2 and all(r["refined"] for r in ex["restarts"])
    assert set(ex["phases_s"]) == {"restarts"} and ex["phases_s"]["restarts"] > 0
    assert rep["deformation"]["all_height_fields"]
    # a sphere needs two pieces, and they make a mold: the verdict comes first and passes
    assert next(iter(rep)) == "verdict" and rep["verdict"]["manufacturable"] is True
    assert rep["verdict"]["reasons"] == []
    assert list(rep)[1:3] == ["schema_version", "unit"] and rep["unit"] == "mm"
    assert {p["manifold_status"] for p in rep["mold"]["pieces"]} == {"NoError"}
    assert all(p["cast_overlap_volume"] >= 0 for p in rep["mold"]["pieces"])
    # one deviation measurement serves the deformation section and the verdict
    assert rep["deformation"]["hausdorff_fraction"] == rep["verdict"]["measured"]["deviation"]["max_deviation_fraction"]
    # nothing beyond the deviation tolerance: the deformation is checked once and no round runs
    rh = rep["repair"]["history"]
    assert rep["repair"]["rounds"] == 0 and len(rh) == 1 and rh[0]["far_faces"] == 0 and rh[0]["dropped"] == 0
    m = rep["mold"]
    assert m["valid_pieces"] == 2 and m["all_removable"] and not m["piece_overlaps"]
    # a great circle in input units, zigzagging along mesh edges: between the
    # circumference (minus chord shortening) and pi/2 times it (edges at most 45 deg off)
    c = 2 * np.pi * 20.0
    assert 0.97 * c < rep["seam_length"] < np.pi / 2 * c
    lab = json.loads((out / "labels.json").read_text())
    assert len(lab["segment_of_face"]) == 1280 and len(lab["segments"]) == 2
    for a in m["artifacts"]:
        assert os.path.getsize(out / a["name"]) == a["size"]
    man = json.loads((out / "mill" / "manifest.json").read_text())
    assert len(man["pieces"]) == 2
    pins = {k["pin_piece"]: k for k in rep["fasteners"]["keys"]}
    for p in man["pieces"]:  # the cavity is a hemisphere of radius 20 in a block: its depth, steep rim, base
        # a registration pin on the piece stands up to half its length above the parting plane
        top = 22.0 + (pins[p["piece"]]["length"] / 2 if p["piece"] in pins else 0.0)
        assert 19.0 < p["milled_depth"] < top and p["steepest_wall_deg"] > 80.0 and p["base_thickness"] > 0
        assert p["min_concave_radius"] is not None and "origin" in p


def test_bad_input_exit_2_one_line(tmp_path):
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"")
    r = subprocess.run(
        [sys.executable, "-m", "app.cli", "segment", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "empty" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "app.cli", "segment", "--out", str(tmp_path / "o"), "--gamma", "-1"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "gamma" in r.stderr and r.stderr.count("\n") == 1
    params = tmp_path / "p.json"
    params.write_text('{"pour_direction": [0, 0, 0]}')
    r = subprocess.run(
        [sys.executable, "-m", "app.cli", "run", "--out", str(tmp_path / "o"), "--params", str(params)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "pour_direction" in r.stderr and r.stderr.count("\n") == 1
    assert "Value error" not in r.stderr and not (tmp_path / "o").exists()


def test_serve_refuses_no_auth_on_public_address(tmp_path, capsys):
    rc = main(["serve", "--data-dir", str(tmp_path), "--host", "0.0.0.0", "--no-auth"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--no-auth is only allowed on loopback" in err[0]


def test_keys_create_list_revoke(tmp_path, capsys):
    assert main(["keys", "create", "--data-dir", str(tmp_path), "--name", "shop"]) == 0
    key = capsys.readouterr().out.strip().splitlines()[-1]
    assert key.startswith("hck_") and len(key) > 40
    assert main(["keys", "list", "--data-dir", str(tmp_path)]) == 0
    kid, name, state = capsys.readouterr().out.split("\t")[:3]
    assert (name, state) == ("shop", "active")
    from app.db import Store
    from app.settings import Settings

    store = Store(Settings(data_dir=str(tmp_path)).db_url)
    assert store.key_owner(key) == kid
    assert main(["keys", "revoke", kid, "--data-dir", str(tmp_path)]) == 0
    assert store.key_owner(key) is None
    assert main(["keys", "revoke", kid, "--data-dir", str(tmp_path)]) == 2  # already revoked


def test_service_files_are_private_and_keys_list_creates_nothing(tmp_path):
    import subprocess
    import sys

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=120)

    empty = tmp_path / "none"
    r = cli("keys", "list", "--data-dir", str(empty))
    assert r.returncode == 2 and "no heightcut database" in r.stderr and not empty.exists()
    d = tmp_path / "data"
    assert cli("keys", "create", "--data-dir", str(d)).returncode == 0
    for p in (d, d / "heightcut.db"):
        assert p.stat().st_mode & 0o077 == 0, oct(p.stat().st_mode)
    first, again = cli("webhook-secret", "--data-dir", str(d)), cli("webhook-secret", "--data-dir", str(d))
    secret = first.stdout.strip()
    assert first.returncode == 0 and secret.startswith("whsec_") and again.stdout.strip() == secret
    assert (d / "webhook_secret").stat().st_mode & 0o077 == 0


def test_webhook_payload_urls_are_absolute_under_the_public_base_url():
    import json

    from app.views import job_view

    job = {"id": "job_1", "status": "succeeded", "mesh_id": "m", "params": "{}", "created_at": 0.0,
           "artifacts": json.dumps([{"name": "report.json", "media_type": "application/json", "size": 1,
                                     "sha256": "0"}])}
    rel, absolute = job_view(dict(job)), job_view(dict(job), "https://api.example.com/")
    assert rel["links"]["self"] == "/v1/jobs/job_1"
    assert absolute["links"]["report"] == "https://api.example.com/v1/jobs/job_1/report"
    assert absolute["artifacts"][0]["url"] == "https://api.example.com/v1/jobs/job_1/artifacts/report.json"


def test_constraint_flags(tmp_path, capsys):
    region = tmp_path / "r.json"
    region.write_text(json.dumps({"name": "everything", "faces": list(range(5856))}))
    rc = main(
        [
            "segment",
            data_path("spot.obj"),
            "--out",
            str(tmp_path / "o"),
            "--directions",
            "30",
            "--no-seam",
            str(region),
            "--quiet",
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "no-seam region everything" in err[0]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"faces": [-3]}]))
    rc = main(["segment", data_path("spot.obj"), "--out", str(tmp_path / "p"), "--no-deform", str(bad), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "no_deform" in err[0] and "greater than or equal to 0" in err[0]


def test_strict_exits_3_when_not_manufacturable(tmp_path, capsys):
    """The same two-piece sphere with a deviation tolerance of 1e-30 (the cast
    matches the input to rounding only) fails on deviation: --strict exits 3,
    the summary line starts with the verdict, report.json names the check."""
    import trimesh

    p = tmp_path / "sphere.stl"
    trimesh.creation.icosphere(2, radius=20.0).export(p)
    out = tmp_path / "run"
    args = ["run", str(p), "--out", str(out), "--directions", "40", "--restarts", "1", "--quiet"]
    assert main([*args, "--max-deviation", "1e-30", "--strict"]) == 3
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("NOT MANUFACTURABLE (deviation")
    rep = json.loads((out / "report.json").read_text())
    assert rep["verdict"]["manufacturable"] is False
    assert [r["check"] for r in rep["verdict"]["reasons"]] == ["deviation"]
    assert main([*args, "--max-deviation", "1e9"]) == 2  # larger than the mesh: refused at once


def _one_line_error(args, capsys):
    with pytest.raises(SystemExit) as exc:
        main(args)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1, err
    return err


def test_usage_errors_are_one_line_with_exit_2(capsys):
    assert "--out" in _one_line_error(["run"], capsys)
    assert "invalid choice" in _one_line_error(["runn"], capsys)
    assert "--directions" in _one_line_error(["run", "--out", "x", "--directions", "many"], capsys)


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.startswith("heightcut ")


def test_bad_output_and_region_files_name_their_flag(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["run", "--out", str(afile), "--quiet"]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["run", "--out", str(tmp_path / "o"), "--no-seam", str(tmp_path / "missing.json"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--no-seam" in err and "--params" not in err and len(err.strip().splitlines()) == 1


def test_each_command_lists_only_its_own_flags(capsys):
    helps = {}
    for cmd in ("facesets", "segment", "run"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        helps[cmd] = capsys.readouterr().out
    assert "--directions" in helps["facesets"] and "--label-cost" not in helps["facesets"]
    assert "--label-cost" in helps["segment"] and "--wall-thickness" not in helps["segment"]
    assert all(f in helps["run"] for f in ("--label-cost", "--wall-thickness", "--strict", "--size"))
    for cmd in ("serve", "worker"):  # concurrent jobs, not the CPU workers of one job
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        assert "--jobs N" in capsys.readouterr().out


def test_a_single_open_triangle_runs_without_numpy_warnings(tmp_path):
    import subprocess
    import sys

    tri = tmp_path / "tri.obj"
    tri.write_text("v 0 0 0\nv 10 0 0\nv 0 10 0\nf 1 2 3\n")
    r = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-m", "app.cli", "run", str(tri), "--out",
                        str(tmp_path / "out"), "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "Warning" not in r.stderr, r.stderr
    assert "1 pieces" in r.stdout


def test_a_memory_budget_that_is_not_a_size_stops_with_one_line():
    """(A run over its budget: tests/app/test_memory.py.)"""
    import subprocess
    import sys

    bad = subprocess.run([sys.executable, "-m", "app.cli", "run", "--out", "/tmp/hc-mem-test", "--memory-budget",
                          "lots"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "size such as 4G" in bad.stderr
