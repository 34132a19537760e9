"""Distributed mode against real PostgreSQL and Redis (private instances, no fakes).

Two API processes and three worker processes on one machine share job records
in PostgreSQL, the Huey queue on Redis and an artifact directory.
"""

import hashlib
import os
import threading
import time

import httpx
import pytest
import sqlalchemy as sa
from helpers.live_server import LiveServer, WorkerProc, job_pids, wait_for
from helpers.meshes import data_path
from helpers.services import PrivatePostgres, PrivateRedis, have_postgres, have_redis

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not (have_postgres() and have_redis()),
        reason="needs PostgreSQL and redis-server binaries (.ci/run installs them)",
    ),
]

TINY = {"directions": 12, "restarts": 1, "arap_iterations": 3}


@pytest.fixture()
def cluster(tmp_path):
    pg = PrivatePostgres()
    pg.start()
    rd = PrivateRedis()
    shared = tmp_path / "shared"
    shared.mkdir()
    env = {
        "HEIGHTCUT_DATABASE_URL": pg.url,
        "HEIGHTCUT_QUEUE_URL": rd.url,
        "HEIGHTCUT_ARTIFACT_STORE": str(shared),
        "HEIGHTCUT_MAX_ACTIVE_JOBS": "100",
    }
    procs = []

    def api(name):
        s = LiveServer(str(tmp_path / name), no_workers=True, env=env)
        os.makedirs(s.data_dir, exist_ok=True)
        procs.append(s)
        return s

    def worker(name):
        w = WorkerProc(str(tmp_path / name), env)
        procs.append(w)
        return w

    yield {"pg": pg, "redis": rd, "env": env, "api": api, "worker": worker, "shared": shared, "tmp": tmp_path}
    for p in procs:
        p.stop()
    rd.destroy()
    pg.destroy()


def _upload(c):
    with open(data_path("spot.obj"), "rb") as fh:
        r = c.post("/v1/meshes", content=fh.read())
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _check_artifacts(c, job):
    names = {a["name"] for a in job["artifacts"]}
    assert {"report.json", "mesh.ply", "labels.json", "preview.glb"} <= names
    rep = [a for a in job["artifacts"] if a["name"] == "report.json"][0]
    r = c.get(rep["url"])
    assert r.status_code == 200 and hashlib.sha256(r.content).hexdigest() == rep["sha256"]


def test_twelve_jobs_two_apis_three_workers_one_killed(cluster):
    a1, a2 = cluster["api"]("api1").start(), cluster["api"]("api2").start()
    key = a1.create_key()
    workers = [cluster["worker"](f"w{i}") for i in range(3)]
    h = {"Authorization": f"Bearer {key}"}
    c1 = httpx.Client(base_url=a1.url, headers=h, timeout=30)
    c2 = httpx.Client(base_url=a2.url, headers=h, timeout=30)
    mid = _upload(c1)
    assert c2.get(f"/v1/meshes/{mid}").status_code == 200  # any API node answers for any record
    jobs = []
    for i in range(12):
        c = c1 if i % 2 == 0 else c2
        r = c.post("/v1/jobs", json={"mesh_id": mid, "params": {**TINY, "seed": i}})
        assert r.status_code == 202, r.text
        jobs.append(r.json()["id"])

    # poll through API 2 the whole time; restart API 1 meanwhile
    errors, polls, stop = [], [0], threading.Event()

    def poller():
        with httpx.Client(base_url=a2.url, headers=h, timeout=30) as c:
            while not stop.is_set():
                for j in jobs:
                    r = c.get(f"/v1/jobs/{j}")
                    polls[0] += 1
                    if r.status_code != 200:
                        errors.append(r.status_code)
                time.sleep(0.1)

    th = threading.Thread(target=poller, daemon=True)
    th.start()
    # kill one worker with SIGKILL while it runs a job
    victim_job, t0 = None, time.monotonic()
    while victim_job is None and time.monotonic() - t0 < 60:
        for j in jobs:
            job = c2.get(f"/v1/jobs/{j}").json()
            if job["status"] == "running" and job_pids(j):
                victim_job = job
                break
        time.sleep(0.05)
    assert victim_job is not None
    with sa.create_engine(cluster["pg"].url).connect() as conn:
        lease_worker = conn.execute(
            sa.text("SELECT lease_worker FROM jobs WHERE id=:i"), {"i": victim_job["id"]}
        ).scalar()
    victim_pid = int(lease_worker.split(":")[1])
    victim = [w for w in workers if w.pid == victim_pid][0]
    victim.kill9()
    t0 = time.monotonic()
    while job_pids(victim_job["id"]) and time.monotonic() - t0 < 5:  # its job process dies with it
        time.sleep(0.1)

    a1.kill9()  # an API node dies and comes back on another port
    a1b = cluster["api"]("api1")
    a1b.start()
    c1 = httpx.Client(base_url=a1b.url, headers=h, timeout=30)

    final = [wait_for(c1 if i % 2 else c2, j, timeout=400) for i, j in enumerate(jobs)]
    stop.set()
    th.join(timeout=10)
    assert [f["status"] for f in final] == ["succeeded"] * 12, [(f["id"], f["status"], f["error"]) for f in final]
    by_id = {f["id"]: f for f in final}
    assert by_id[victim_job["id"]]["attempts"] >= 2  # re-run after its worker died
    for f in final:
        _check_artifacts(c2, f)
    with sa.create_engine(cluster["pg"].url).connect() as conn:
        rows = conn.execute(sa.text("SELECT id, status FROM jobs")).all()
    assert sorted(r[0] for r in rows) == sorted(jobs) and {r[1] for r in rows} == {"succeeded"}
    assert errors == [] and polls[0] > 50, (errors[:10], polls[0])


def test_two_workers_never_hold_one_job(cluster):
    """The lease: of two claims one wins; a worker whose lease was taken over can no longer write."""
    from app.db import Store

    st = Store(cluster["pg"].url)
    st.create_schema()
    job = st.create_job("k", "m", {}, None).job
    results = []
    barrier = threading.Barrier(8)

    def claim():
        barrier.wait()
        results.append(Store(cluster["pg"].url).claim(job["id"], "w"))

    ts = [threading.Thread(target=claim) for _ in range(8)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    wins = [r for r in results if r is not None]
    assert len(wins) == 1
    lease = wins[0].lease
    assert st.requeue(job["id"], lease, "test: worker looked dead")
    second = st.claim(job["id"], "w2")
    assert second is not None and second.attempt == 2
    assert st.heartbeat(job["id"], lease) == (False, False)  # the old owner lost it
    assert not st.finish(job["id"], lease, "succeeded")
    assert st.finish(job["id"], second.lease, "succeeded")


def test_postgres_outage_503_then_recovery(cluster):
    api = cluster["api"]("api").start()
    key = api.create_key()
    cluster["worker"]("w0")
    cluster["worker"]("w1")
    h = {"Authorization": f"Bearer {key}"}
    with httpx.Client(base_url=api.url, headers=h, timeout=30) as c:
        mid = _upload(c)
        jobs = [
            c.post("/v1/jobs", json={"mesh_id": mid, "params": {**TINY, "directions": 30, "seed": i}}).json()["id"]
            for i in range(3)
        ]
        wait_for(c, jobs[0], statuses=("running",), timeout=60)
        cluster["pg"].stop()
        time.sleep(0.5)
        for _ in range(3):
            r = c.get(f"/v1/jobs/{jobs[0]}", headers={"Authorization": "Bearer other-key-not-cached"})
            assert r.status_code == 503, r.text
            assert (
                r.headers["content-type"].startswith("application/problem+json") and int(r.headers["retry-after"]) > 0
            )
        r = c.get(f"/v1/jobs/{jobs[0]}")  # cached key, record lookup fails: still 503, never 500
        assert r.status_code == 503, r.text
        assert c.get("/healthz").status_code == 200
        assert c.get("/readyz").status_code == 503
        time.sleep(4)  # longer than the heartbeat timeout
        cluster["pg"].start()
        final = [wait_for(c, j, timeout=300) for j in jobs]
        assert c.get("/readyz").status_code == 200
    assert [f["status"] for f in final] == ["succeeded"] * 3, [(f["status"], f["error"]) for f in final]
