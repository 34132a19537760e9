"""Worker housekeeping (app.worker, app.delivery): leftovers swept, callbacks on their own threads."""

import os
import threading
import time

from app.db import Store
from app.delivery import Deliveries
from app.settings import Settings
from app.worker import INCOMING_MAX_AGE_S, sweep_leftovers


def test_sweep_removes_dead_attempts_and_stale_uploads(tmp_path):
    s = Settings(data_dir=str(tmp_path))
    st = Store(s.db_url)
    st.create_schema()
    done = st.create_job("k", "m", {}, None).job
    running = st.create_job("k", "m", {}, None).job
    for _ in range(2):  # attempt 1 died, attempt 2 is running
        claim = st.claim(running["id"], "w")
        if claim.attempt == 1:
            st.requeue(running["id"], claim.lease, "died")
    c = st.claim(done["id"], "w")
    st.finish(done["id"], c.lease, "succeeded")
    dirs = {
        "gone": os.path.join(s.jobs_dir, "job_missing", "attempt-1.tmp"),
        "done": os.path.join(s.jobs_dir, done["id"], "attempt-1.tmp"),
        "old": os.path.join(s.jobs_dir, running["id"], "attempt-1.tmp"),
        "live": os.path.join(s.jobs_dir, running["id"], "attempt-2.tmp"),
    }
    for d in dirs.values():
        os.makedirs(d)
    incoming = os.path.join(s.meshes_dir, "_incoming")
    os.makedirs(incoming)
    stale, fresh = os.path.join(incoming, "a.part"), os.path.join(incoming, "b.part")
    for p in (stale, fresh):
        open(p, "wb").close()
    past = time.time() - INCOMING_MAX_AGE_S - 10
    os.utime(stale, (past, past))
    assert sweep_leftovers(s, st) == {"attempt_dirs": 3, "uploads": 1}
    assert [k for k, d in dirs.items() if os.path.exists(d)] == ["live"]
    assert os.listdir(incoming) == ["b.part"]


def test_a_hanging_delivery_blocks_neither_submit_nor_the_others():
    statuses: dict[str, list[str]] = {}
    release = threading.Event()
    calls: dict[str, int] = {}

    def attempt(job_id):
        calls[job_id] = calls.get(job_id, 0) + 1
        if job_id == "hang":
            release.wait(20)
            return "retry"
        if job_id == "flaky":
            return "delivered" if calls[job_id] == 3 else "retry"
        if job_id == "refused":
            return "failed"
        return "delivered"

    d = Deliveries(attempt, lambda j, s: statuses.setdefault(j, []).append(s), threads=2, delays=(0.05, 0.05, 0.05))
    t = time.perf_counter()
    for j in ("hang", "flaky", "ok", "refused"):
        d.submit(j)
    assert time.perf_counter() - t < 0.1  # submit never waits for a delivery
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and not all(statuses.get(j, [""])[-1] in ("delivered", "failed")
                                                   for j in ("flaky", "ok", "refused")):
        time.sleep(0.02)
    assert statuses["ok"] == ["delivered"] and statuses["refused"] == ["failed"]
    assert statuses["flaky"] == ["retrying", "retrying", "delivered"] and calls["flaky"] == 3
    assert d.in_flight() == {"hang"}
    d.submit("hang")  # already under way: not doubled
    release.set()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and statuses.get("hang", [""])[-1] != "failed":
        time.sleep(0.02)
    assert statuses["hang"] == ["retrying"] * 3 + ["failed"] and calls["hang"] == 4  # 1 try + 3 retries
    d.close()


def test_an_internal_job_error_names_a_reference_not_the_exception(tmp_path, monkeypatch, capsys):
    import json

    from helpers.meshes import data_path

    import pipeline.run
    from app import jobrun

    monkeypatch.setenv("HEIGHTCUT_DATA_DIR", str(tmp_path))
    s = Settings.from_env()
    st = Store(s.db_url)
    st.create_schema()
    st.add_mesh("k", "0" * 64, "obj", 1, {"triangles": 5856}, data_path("spot.obj"), "mesh_1")
    job = st.create_job("k", "mesh_1", {"directions": 12}, None).job

    def boom(*a, **kw):
        raise RuntimeError("password=hunter2 at /srv/secret/config.py")

    monkeypatch.setattr(pipeline.run, "run_pipeline", boom)
    work = tmp_path / "attempt-1.tmp"
    work.mkdir()
    assert jobrun.main(["--job", job["id"], "--lease", "x", "--work", str(work)]) == 1
    err = json.loads((work / "_error.json").read_text())
    assert "hunter2" not in json.dumps(err) and f"reference {job['id']}/attempt-1.tmp" in err["detail"]
    assert "hunter2" in capsys.readouterr().err  # the operator's log keeps the traceback


def test_record_writes_retry_through_an_outage_then_give_up():
    from app.worker import _retrying

    calls = []

    def flaky():
        calls.append(time.monotonic())
        if len(calls) < 3:
            raise OSError("database unreachable")
        return "written"

    assert _retrying(flaky, patience_s=30) == "written" and len(calls) == 3
    assert 0.4 < calls[1] - calls[0] < 1.5  # backoff starts at half a second

    def down():
        raise OSError("still down")

    t = time.monotonic()
    try:
        _retrying(down, patience_s=0.8)
    except OSError as exc:
        assert "still down" in str(exc) and time.monotonic() - t < 5
    else:
        raise AssertionError("a write that never succeeds must raise")


def test_jobs_stored_with_operator_keys_still_read():
    """Jobs recorded when workers and max_triangles were job parameters: the view drops them
    (so the viewer's re-run posts valid params) and the job still parses."""
    import json

    from app.views import job_view
    from pipeline.params import JobParams, stored_params

    old = {"direction_budget": 30, "workers": 4, "max_triangles": 100000}
    view = job_view({"id": "job_1", "status": "queued", "mesh_id": "m", "params": json.dumps(old), "created_at": 0.0})
    assert view["params"] == {"direction_budget": 30}
    assert JobParams(**stored_params(old)).direction_budget == 30


def test_memory_budget_sizes_and_default():
    import pytest

    from app.settings import parse_size

    assert [parse_size(x) for x in ("4G", "500M", "1.5g", "2048", "64KiB", "1GB")] == [
        4 << 30, 500 << 20, int(1.5 * (1 << 30)), 2048, 64 << 10, 1 << 30]
    for bad in ("lots", "-1G", "inf", "4Q"):
        with pytest.raises(ValueError, match="size such as"):
            parse_size(bad)
    with pytest.raises(ValueError, match="memory_budget"):
        Settings.from_env({"HEIGHTCUT_MEMORY_BUDGET": "many"})
    assert Settings(memory_budget="3G").job_memory_bytes == 3 << 30
    two = Settings(workers=2).job_memory_bytes
    assert 0 < two < Settings(workers=1).job_memory_bytes  # shared between the job slots
