"""End to end against a real ``heightcut serve`` process over HTTP.

Upload, run, poll with progress, download and verify every artifact; cancel a
running job; a job process killed with SIGKILL is retried; the whole server
killed with SIGKILL and restarted finishes both its running and its queued job;
callbacks arrive signed.
"""

import base64
import hashlib
import hmac
import http.server
import io
import json
import os
import threading
import time
import zipfile

import httpx
import pytest
from helpers.live_server import LiveServer, job_pids, wait_for
from helpers.meshes import data_path

SMALL = {"directions": 16, "restarts": 1, "arap_iterations": 5}


@pytest.fixture()
def server(tmp_path):
    # the callback tests listen on loopback, which callbacks may reach only when allowed
    srv = LiveServer(str(tmp_path / "data"), workers=1, env={"HEIGHTCUT_CALLBACK_ALLOW": "127.0.0.1"})
    os.makedirs(srv.data_dir, exist_ok=True)
    key = srv.create_key()
    srv.start()
    client = httpx.Client(base_url=srv.url, headers={"Authorization": f"Bearer {key}"}, timeout=30)
    yield srv, client
    client.close()
    srv.stop()


def _upload(client, name):
    with open(data_path(name), "rb") as fh:
        r = client.post("/v1/meshes", content=fh.read(), headers={"Content-Type": "application/octet-stream"})
    assert r.status_code == 201, r.text
    return r.json()


def _job(client, mesh_id, params=SMALL, **kw):
    r = client.post("/v1/jobs", json={"mesh_id": mesh_id, "params": params, **kw})
    assert r.status_code == 202, r.text
    return r.json()


@pytest.mark.slow
def test_bunny_job_end_to_end(server):
    srv, client = server
    mesh = _upload(client, "stanford-bunny.obj")
    assert mesh["triangles"] == 69451 and mesh["watertight"] is False and mesh["format"] == "obj"
    job = _job(client, mesh["id"], {**SMALL, "directions": 12})
    stages = []
    done = wait_for(client, job["id"], seen_stages=stages, timeout=300)
    assert done["status"] == "succeeded", done["error"]
    moving = {s for s, p in stages if 0 < p < 100}
    assert len({s for s, _ in stages} & {"facesets", "segment", "deform", "mold"}) >= 2, stages
    assert moving, f"no stage reported a partial percent: {stages}"
    names = {a["name"] for a in done["artifacts"]}
    assert {"report.json", "mesh.ply", "labels.json", "assembly.3mf", "preview.glb", "mill/manifest.json"} <= names
    assert any(n.startswith("pieces/piece_") for n in names)
    for a in done["artifacts"]:
        r = client.get(a["url"])
        assert r.status_code == 200, a
        assert hashlib.sha256(r.content).hexdigest() == a["sha256"] and len(r.content) == a["size"]
        assert int(r.headers["content-length"]) == a["size"] and r.headers["etag"] == f'"{a["sha256"]}"'
        assert client.get(a["url"], headers={"If-None-Match": r.headers["etag"]}).status_code == 304
    report = client.get(f"/v1/jobs/{job['id']}/report").json()
    assert report["pieces"] >= 2 and report["input"]["triangles"] == 69451
    z = zipfile.ZipFile(io.BytesIO(client.get(f"/v1/jobs/{job['id']}/bundle.zip").content))
    assert set(z.namelist()) == names
    assert (
        hashlib.sha256(z.read("report.json")).hexdigest()
        == {a["name"]: a for a in done["artifacts"]}["report.json"]["sha256"]
    )
    # nothing half-written is left beside the artifacts
    job_dir = os.path.join(srv.data_dir, "jobs", job["id"])
    assert sorted(os.listdir(job_dir)) == ["bundle.zip", "out"]


def test_cancel_running_job(server):
    srv, client = server
    mesh = _upload(client, "stanford-bunny.obj")
    job = _job(client, mesh["id"], {"directions": 300, "restarts": 2})
    wait_for(client, job["id"], statuses=("running",), timeout=60)
    t0 = time.monotonic()
    while not job_pids(job["id"]) and time.monotonic() - t0 < 20:
        time.sleep(0.1)
    assert job_pids(job["id"])
    r = client.post(f"/v1/jobs/{job['id']}/cancel")
    assert r.status_code == 202
    t_cancel = time.monotonic()
    done = wait_for(client, job["id"], timeout=30)
    took = time.monotonic() - t_cancel
    assert done["status"] == "canceled" and done["artifacts"] == []
    assert took < 5.0, f"cancel took {took:.1f} s"
    time.sleep(0.5)
    assert job_pids(job["id"]) == []  # the job process is gone
    assert client.post(f"/v1/jobs/{job['id']}/cancel").status_code == 409


@pytest.mark.slow  # 6-8 s
def test_killed_job_process_is_retried(server):
    srv, client = server
    mesh = _upload(client, "spot.obj")
    job = _job(client, mesh["id"], {**SMALL, "directions": 40})
    t0 = time.monotonic()
    while not job_pids(job["id"]) and time.monotonic() - t0 < 30:
        time.sleep(0.05)
    for pid in job_pids(job["id"]):
        os.kill(pid, 9)
    done = wait_for(client, job["id"], timeout=180)
    assert done["status"] == "succeeded", done["error"]
    assert done["attempts"] == 2


@pytest.mark.slow  # 12-18 s
def test_server_killed_and_restarted_finishes_running_and_queued(tmp_path):
    srv = LiveServer(str(tmp_path / "data"), workers=1)
    os.makedirs(srv.data_dir)
    key = srv.create_key()
    srv.start()
    h = {"Authorization": f"Bearer {key}"}
    with httpx.Client(base_url=srv.url, headers=h, timeout=30) as c:
        mesh = _upload(c, "spot.obj")
        a = _job(c, mesh["id"], {**SMALL, "directions": 60})
        b = _job(c, mesh["id"], SMALL)
        wait_for(c, a["id"], statuses=("running",), timeout=60)
        while not job_pids(a["id"]):
            time.sleep(0.05)
        assert c.get(f"/v1/jobs/{b['id']}").json()["status"] == "queued"
    srv.kill9()
    time.sleep(0.5)
    assert job_pids(a["id"]) == []  # the job process died with its server
    srv2 = LiveServer(srv.data_dir, workers=1)
    srv2.start()
    try:
        with httpx.Client(base_url=srv2.url, headers=h, timeout=30) as c:
            da = wait_for(c, a["id"], timeout=240)
            db = wait_for(c, b["id"], timeout=240)
        assert da["status"] == "succeeded" and db["status"] == "succeeded", (da["error"], db["error"])
        assert da["attempts"] == 2 and db["attempts"] == 1
    finally:
        srv2.stop()


class _Hook(http.server.BaseHTTPRequestHandler):
    received: list = []
    fail_first = 1

    def do_POST(self):  # noqa: N802
        body = self.rfile.read(int(self.headers["Content-Length"]))
        if _Hook.fail_first > 0:
            _Hook.fail_first -= 1
            self.send_response(503)
            self.end_headers()
            return
        _Hook.received.append((dict(self.headers), body))
        self.send_response(204)
        self.end_headers()

    def log_message(self, *a):
        pass


@pytest.mark.slow  # 6-8 s
def test_callback_signed_and_retried(server):
    srv, client = server
    hook = http.server.HTTPServer(("127.0.0.1", 0), _Hook)
    threading.Thread(target=hook.serve_forever, daemon=True).start()
    try:
        mesh = _upload(client, "spot.obj")
        job = _job(client, mesh["id"], SMALL, callback_url=f"http://127.0.0.1:{hook.server_port}/hook")
        done = wait_for(client, job["id"], timeout=180)
        assert done["status"] == "succeeded"
        t0 = time.monotonic()
        while not _Hook.received and time.monotonic() - t0 < 30:
            time.sleep(0.1)
        assert _Hook.received, "no callback arrived"
        headers, body = _Hook.received[0]
        headers = {k.lower(): v for k, v in headers.items()}
        with open(os.path.join(srv.data_dir, "webhook_secret")) as fh:
            secret = base64.b64decode(fh.read().strip().removeprefix("whsec_"))
        signed = f"{headers['webhook-id']}.{headers['webhook-timestamp']}.".encode() + body
        expected = "v1," + base64.b64encode(hmac.new(secret, signed, hashlib.sha256).digest()).decode()
        assert headers["webhook-signature"] == expected
        msg = json.loads(body)
        assert msg["type"] == "job.succeeded" and msg["data"]["id"] == job["id"]
        # the verdict of report.json travels with the job, in the API and in the webhook
        report = client.get(f"/v1/jobs/{job['id']}/report").json()["verdict"]
        for view in (done, msg["data"]):
            assert view["verdict"]["manufacturable"] is report["manufacturable"]
            assert [r["check"] for r in view["verdict"]["reasons"]] == [r["check"] for r in report["reasons"]]
        t0 = time.monotonic()
        while client.get(f"/v1/jobs/{job['id']}").json()["callback_status"] != "delivered":
            assert time.monotonic() - t0 < 10
            time.sleep(0.1)
    finally:
        hook.shutdown()


@pytest.mark.slow  # 6-8 s
def test_job_time_limit(tmp_path):
    srv = LiveServer(str(tmp_path / "data"), workers=1, env={"HEIGHTCUT_JOB_TIMEOUT_S": "1.5"})
    os.makedirs(srv.data_dir)
    key = srv.create_key()
    srv.start()
    try:
        with httpx.Client(base_url=srv.url, headers={"Authorization": f"Bearer {key}"}, timeout=30) as c:
            mesh = _upload(c, "stanford-bunny.obj")
            job = _job(c, mesh["id"], {"directions": 300})
            done = wait_for(c, job["id"], timeout=60)
        assert done["status"] == "failed"
        assert done["error"]["title"] == "Time limit exceeded" and "1.5 s" in done["error"]["detail"]
        assert job_pids(job["id"]) == []
    finally:
        srv.stop()


@pytest.mark.slow
def test_readme_walkthrough_runs_verbatim(server, tmp_path):
    import re
    import subprocess

    srv, client = server
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    with open(os.path.join(root, "README.md")) as fh:
        readme = fh.read()
    block = re.search(r"<!-- walkthrough:start -->\n```sh\n(.*?)```\n<!-- walkthrough:end -->", readme, re.S).group(1)
    key = client.headers["Authorization"].split()[1]
    env = {k: v for k, v in os.environ.items() if k != "MESH"}
    env.update(HC=srv.url, KEY=key)
    jobs = []
    for run in range(2):  # the block is safe to run again, against the same server
        out = subprocess.run(["bash", "-c", block], cwd=tmp_path, env=env, capture_output=True, text=True,
                             timeout=300)
        assert out.returncode == 0, f"run {run}: " + out.stderr + out.stdout
        assert out.stdout.strip().splitlines()[-1].startswith("succeeded")
        assert json.load(open(tmp_path / "report.json"))["pieces"] >= 2
        assert zipfile.ZipFile(tmp_path / "bundle.zip").testzip() is None
        assert (tmp_path / "piece_00.stl").stat().st_size > 84
        jobs.append(json.load(open(tmp_path / "report.json"))["params"])
    meshes = {j["mesh_id"] for j in client.get("/v1/jobs").json()["items"]}
    assert len(client.get("/v1/jobs").json()["items"]) == 2 and len(meshes) == 1  # one mesh, two jobs
    # a refused request stops the block at once, with the problem on the terminal
    bad = subprocess.run(["bash", "-c", block], cwd=tmp_path, env={**env, "KEY": "hck_wrong"}, capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode != 0 and "401" in bad.stderr and "unbound" not in bad.stderr, bad.stderr


@pytest.mark.slow  # 12-18 s
def test_rerun_from_job_with_constraint(server):
    srv, client = server
    mesh = _upload(client, "spot.obj")
    first = wait_for(client, _job(client, mesh["id"], SMALL)["id"], timeout=180)
    assert first["status"] == "succeeded"
    region = {"name": "patch", "strokes": [{"points": [[-0.47, 0.0, 0.0]], "radius": 0.4}]}
    r = client.post(
        "/v1/jobs", json={"mesh_id": mesh["id"], "from_job": first["id"], "params": {**SMALL, "no_seam": [region]}}
    )
    assert r.status_code == 202, r.text
    second = wait_for(client, r.json()["id"], timeout=180)
    assert second["status"] == "succeeded" and second["from_job"] == first["id"], second["error"]
    rep = client.get(f"/v1/jobs/{second['id']}/report").json()
    assert rep["constraints"]["started_from_previous"] and rep["constraints"]["no_seam_faces"] > 0


class _Hang(http.server.BaseHTTPRequestHandler):
    def do_POST(self):  # noqa: N802 (http.server's name)
        time.sleep(25)  # longer than the delivery's 10 s timeout

    def log_message(self, *a):
        pass


@pytest.mark.slow
def test_a_hanging_callback_does_not_delay_the_next_job(server):
    """One job slot, one tenant's endpoint that never answers: the next job starts at once
    (deliveries run on their own threads, not on the job slot)."""
    srv, client = server
    hook = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Hang)
    hook.daemon_threads = True
    threading.Thread(target=hook.serve_forever, daemon=True).start()
    try:
        mesh = _upload(client, "spot.obj")
        a = _job(client, mesh["id"], SMALL, callback_url=f"http://127.0.0.1:{hook.server_port}/hook")
        assert wait_for(client, a["id"], timeout=180)["status"] == "succeeded"
        b = _job(client, mesh["id"], {**SMALL, "seed": 1})
        t0 = time.monotonic()
        while client.get(f"/v1/jobs/{b['id']}").json()["status"] == "queued":
            assert time.monotonic() - t0 < 5, "the next job waited for the hanging callback"
            time.sleep(0.1)
        assert client.get(f"/v1/jobs/{a['id']}").json()["callback_status"] in ("pending", "retrying")
        assert wait_for(client, b["id"], timeout=180)["status"] == "succeeded"
    finally:
        hook.shutdown()


def test_a_client_cut_off_mid_upload_leaves_no_file_and_no_traceback(server):
    import socket

    srv, client = server
    key = client.headers["Authorization"]
    part = b'--XX\r\nContent-Disposition: form-data; name="file"; filename="a.stl"\r\n\r\n'
    for path, ctype, body in (("/v1/meshes", "application/octet-stream", b"solid x\n" * 1000),
                              ("/v1/jobs", "multipart/form-data; boundary=XX", part + b"solid x\n" * 1000),
                              ("/v1/jobs", "application/json", b'{"mesh_id": "')):
        s = socket.create_connection(("127.0.0.1", srv.port))
        s.sendall(f"POST {path} HTTP/1.1\r\nHost: x\r\nAuthorization: {key}\r\nContent-Type: {ctype}\r\n"
                  f"Content-Length: 5000000\r\n\r\n".encode() + body)
        time.sleep(0.3)
        s.close()
    time.sleep(1.0)
    assert client.get("/healthz").status_code == 200
    assert os.listdir(os.path.join(srv.data_dir, "meshes", "_incoming")) == []
    with open(srv.log_path) as fh:
        assert "Traceback" not in fh.read()


@pytest.mark.slow  # 6-8 s
def test_python_client_against_a_live_server(server, tmp_path):
    from app.client import ApiError, Client

    srv, client = server
    hc = Client(srv.url, api_key=client.headers["Authorization"].split()[1])
    mesh = hc.upload(hc.sample("spot.obj"))
    assert mesh["triangles"] == 5856 and hc.upload(data_path("spot.obj"))["id"] == mesh["id"]
    job = hc.create_job(mesh["id"], SMALL)
    seen = []
    done = hc.wait(job["id"], poll_s=0.5, timeout_s=180, progress=lambda j: seen.append(j["progress"]))
    assert done["status"] == "succeeded" and seen[-1]["overall_percent"] == 100.0
    assert [p["overall_percent"] for p in seen] == sorted(p["overall_percent"] for p in seen)
    assert hc.report(job["id"])["verdict"]["manufacturable"] == done["verdict"]["manufacturable"]
    piece = hc.download(job["id"], "pieces/piece_00.stl", str(tmp_path / "p.stl"))
    assert os.path.getsize(piece) > 84
    assert zipfile.ZipFile(hc.download_bundle(job["id"], str(tmp_path / "b.zip"))).testzip() is None
    with pytest.raises(ApiError) as bad:
        Client(srv.url, api_key="hck_wrong").job(job["id"])
    assert bad.value.status == 401 and "unknown or revoked" in bad.value.problem["detail"]
    with pytest.raises(ApiError) as missing:
        hc.job("job_nope")
    assert missing.value.status == 404


@pytest.mark.slow  # 5-8 s
def test_a_job_over_its_memory_budget_fails_once_with_that_reason(tmp_path):
    """The estimate is scaled to nothing (factor 0), so the job starts; the watch
    on its process tree stops it once it holds more than 150 MB."""
    srv = LiveServer(str(tmp_path / "data"), workers=1,
                     env={"HEIGHTCUT_MEMORY_BUDGET": "150M", "HEIGHTCUT_MEMORY_ESTIMATE_FACTOR": "0"})
    os.makedirs(srv.data_dir, exist_ok=True)
    key = srv.create_key()
    srv.start()
    try:
        with httpx.Client(base_url=srv.url, headers={"Authorization": f"Bearer {key}"}, timeout=30) as client:
            mesh = _upload(client, "spot.obj")
            done = wait_for(client, _job(client, mesh["id"])["id"], timeout=120)
            assert done["status"] == "failed" and done["attempts"] == 1, done
            assert done["error"]["type"].endswith("/memory-limit") and "not retried" in done["error"]["detail"]
            assert "150 MiB" in done["error"]["detail"]
    finally:
        srv.stop()


@pytest.mark.slow  # 4-6 s
def test_a_job_estimated_over_its_memory_budget_is_refused_when_submitted(tmp_path):
    srv = LiveServer(str(tmp_path / "data"), workers=1, env={"HEIGHTCUT_MEMORY_BUDGET": "200M"})
    os.makedirs(srv.data_dir, exist_ok=True)
    key = srv.create_key()
    srv.start()
    try:
        with httpx.Client(base_url=srv.url, headers={"Authorization": f"Bearer {key}"}, timeout=30) as client:
            mesh = _upload(client, "spot.obj")
            r = client.post("/v1/jobs", json={"mesh_id": mesh["id"], "params": {"directions": 600}})
            assert r.status_code == 422 and r.headers["content-type"].startswith("application/problem+json")
            body = r.json()
            assert body["type"].endswith("/memory-estimate"), body
            assert "5,856 faces x 600 directions" in body["detail"] and "budget of 200 MiB" in body["detail"]
            assert client.get("/v1/jobs").json()["items"] == []  # nothing was queued
            assert client.get(f"/v1/meshes/{mesh['id']}").status_code == 200  # the mesh stays
    finally:
        srv.stop()
