"""Job queue and workers on Huey.

Embedded mode keeps the queue in SQLite beside the job records
(``SqliteHuey``); ``HEIGHTCUT_QUEUE_URL=redis://...`` moves the same tasks to
``RedisHuey`` for many machines.

A Huey worker thread runs :func:`supervise`: it claims the job (a lease in the
job record), starts the pipeline in a child process (``python -m
app.jobrun``), renews the lease every ``heartbeat_s``, kills the child's
process group on cancel, on the time limit or when the lease was lost, and
records the outcome. Artifacts are written into a temporary directory that is
renamed into place only when the job succeeded, so they appear all at once or
not at all. A reaper thread in every worker process re-queues jobs whose lease
expired (their worker died: kill -9, machine loss) until ``max_attempts``,
then fails them with a clear error, and re-enqueues queued jobs that are
missing from the queue (a crash between the record and the enqueue).
"""

from __future__ import annotations

import base64
import contextlib
import ctypes
import datetime
import glob
import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid

import tenacity
from huey import RedisHuey, SqliteHuey
from huey.api import Huey

from app.callbacks import CallbackRefused, allow_list, check_url, post
from app.db import Store
from app.delivery import ORPHAN_AFTER_S, Deliveries
from app.memory import MemoryWatch, describe
from app.settings import Settings
from app.views import job_view, problem, rfc3339
from pipeline.artifacts import sha256_file

log = logging.getLogger("heightcut.worker")

MEDIA_TYPES = {
    ".ply": "application/vnd.ply",
    ".stl": "model/stl",
    ".json": "application/json",
    ".npz": "application/octet-stream",
    ".3mf": "model/3mf",
    ".glb": "model/gltf-binary",
    ".png": "image/png",
    ".txt": "text/plain",
}

EXIT_INPUT = 2  # jobrun: the input or the params were refused (no retry)
EXIT_ERROR = 1  # jobrun: an unexpected error (no retry; the log is kept)
EXIT_TRANSIENT = 3  # jobrun: the database was unreachable (re-queued like a crash)
EXIT_MEMORY = 4  # jobrun: the job outgrew its memory limit (deterministic: no retry)


def _retrying(fn, *args, patience_s: float = 300.0, **kw):
    """Call a job-record write, retrying through a database outage: waits 0.5, 1, 2, 4, 5, 5 ... s
    (tenacity), for at most ``patience_s``, then raises the last error."""
    retry = tenacity.Retrying(
        stop=tenacity.stop_after_delay(patience_s),
        wait=tenacity.wait_exponential(multiplier=0.5, min=0.5, max=5.0),
        before_sleep=lambda state: log.warning("database write %s failed (%s); retrying in %.1f s",
                                               getattr(fn, "__name__", fn), state.outcome.exception(),
                                               state.next_action.sleep),
        reraise=True,
    )
    return retry(fn, *args, **kw)


class Runtime:
    """Settings, store and queue of one process (API or worker)."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.store = Store(settings.db_url)
        self.store.create_schema()
        os.makedirs(settings.jobs_dir, exist_ok=True)
        os.makedirs(os.path.join(settings.meshes_dir, "_incoming"), exist_ok=True)
        self.huey = make_huey(settings)
        self.run_job = self.huey.task(name="run_job")(self._run_job)
        self._deliveries: Deliveries | None = None
        self._deliveries_lock = threading.Lock()
        self.worker_id = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"

    # ----------------------------------------------------------- enqueue
    def enqueue(self, job_id: str) -> None:
        self.run_job(job_id)

    def pending_job_ids(self) -> set[str]:
        out = set()
        for t in self.huey.pending():
            if getattr(t, "name", "") == "run_job" and t.args:
                out.add(t.args[0])
        return out

    # ------------------------------------------------------------- tasks
    def _run_job(self, job_id: str) -> None:
        supervise(self, job_id)

    @property
    def deliveries(self) -> Deliveries:
        """This process's callback delivery threads (started on first use)."""
        with self._deliveries_lock:
            if self._deliveries is None:
                self._deliveries = Deliveries(self.attempt_webhook, self.store.set_callback_status,
                                              self.settings.callback_threads)
            return self._deliveries

    def attempt_webhook(self, job_id: str) -> str:
        """One POST of the job's body to its callback (see :mod:`app.callbacks`):
        ``"delivered"``, ``"failed"`` (refused URL, no retry) or ``"retry"``."""
        job = self.store.get_job(None, job_id)
        if job is None or not job.get("callback_url"):
            return "failed"
        self.store.set_callback_status(job_id, job.get("callback_status") or "pending", at=time.time())
        body = json.dumps(
            {"type": f"job.{job['status']}", "timestamp": rfc3339(time.time()),
             "data": job_view(job, self.settings.public_base_url)},
            separators=(",", ":"),
        ).encode()
        msg_id = f"msg_{job_id}_{job['status']}"
        headers = sign_webhook(webhook_secret(self.settings), msg_id, int(time.time()), body)
        headers["Content-Type"] = "application/json"
        try:
            target = check_url(job["callback_url"], allow_list(self.settings.callback_allow))
        except CallbackRefused as exc:  # deterministic: no retry
            log.warning("callback of %s refused: %s", job_id, exc)
            return "failed"
        try:
            code = post(target, body, headers)
        except OSError as exc:
            log.info("callback of %s failed: %s", job_id, exc)
            return "retry"
        return "delivered" if 200 <= code < 300 else "retry"

    def notify(self, job_id: str) -> None:
        """Deliver a finished job's callback on the delivery threads (returns at once)."""
        job = self.store.get_job(None, job_id)
        if job is not None and job.get("callback_url"):
            self.store.set_callback_status(job_id, "pending", at=time.time())
            self.deliveries.submit(job_id)

    # ------------------------------------------------------------ reaper
    def reap_once(self) -> dict:
        """Re-queue or fail jobs whose lease expired; re-enqueue lost queued jobs."""
        s = self.settings
        now = time.time()
        requeued = failed = reenqueued = canceled = 0
        for job in self.store.stale_running(now - s.heartbeat_timeout_s):
            if job["attempts"] >= s.max_attempts:
                err = problem(
                    "worker-died",
                    "Worker died",
                    500,
                    f"the worker running this job stopped responding {job['attempts']} times "
                    f"(limit {s.max_attempts}); the job was given up",
                )
                if self.store.fail_unleased(job["id"], job["lease"], err):
                    failed += 1
                    self.notify(job["id"])
            else:
                now_status = self.store.requeue(
                    job["id"], job["lease"], f"re-queued: worker {job['lease_worker']} stopped responding")
                if now_status == "queued":
                    requeued += 1
                    self.enqueue(job["id"])
                elif now_status == "canceled":
                    canceled += 1
                    self.notify(job["id"])
        pending = None
        for job in self.store.queued_before(now - max(10.0, 2 * s.heartbeat_timeout_s)):
            if pending is None:
                pending = self.pending_job_ids()
            if job["id"] not in pending:
                self.store.touch_enqueued(job["id"])
                self.enqueue(job["id"])
                reenqueued += 1
        busy = self.deliveries.in_flight()
        orphans = [j for j in self.store.orphan_callbacks(now - ORPHAN_AFTER_S) if j not in busy]
        for job_id in orphans:
            self.deliveries.submit(job_id)
        return {"requeued": requeued, "failed": failed, "reenqueued": reenqueued, "canceled": canceled,
                "callbacks": len(orphans)}


#: Uploads still in ``meshes/_incoming`` after this long were left by a killed server.
INCOMING_MAX_AGE_S = 3600.0
#: How often a worker sweeps leftovers (besides at start-up).
SWEEP_PERIOD_S = 600.0


def sweep_leftovers(settings: Settings, store: Store, now: float | None = None) -> dict:
    """Remove what killed processes left behind: attempt directories of jobs that
    are not running that attempt, and uploads older than :data:`INCOMING_MAX_AGE_S`.

    Returns
    -------
    dict
        ``{"attempt_dirs": n, "uploads": m}`` removed.
    """
    now = time.time() if now is None else now
    removed = {"attempt_dirs": 0, "uploads": 0}
    for tmp in glob.glob(os.path.join(settings.jobs_dir, "*", "attempt-*.tmp")):
        job_id = os.path.basename(os.path.dirname(tmp))
        job = store.get_job(None, job_id)
        current = job is not None and job["status"] == "running" and tmp.endswith(f"attempt-{job['attempts']}.tmp")
        if not current:
            shutil.rmtree(tmp, ignore_errors=True)
            removed["attempt_dirs"] += 1
    incoming = os.path.join(settings.meshes_dir, "_incoming")
    for name in os.listdir(incoming) if os.path.isdir(incoming) else []:
        path = os.path.join(incoming, name)
        with contextlib.suppress(OSError):
            if now - os.path.getmtime(path) > INCOMING_MAX_AGE_S:
                os.unlink(path)
                removed["uploads"] += 1
    return removed


def make_huey(settings: Settings) -> Huey:
    if settings.queue_url.startswith("redis"):
        return RedisHuey("heightcut", url=settings.queue_url, results=False, blocking=True)
    path = os.path.abspath(os.path.join(settings.data_dir, "queue.db"))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    return SqliteHuey("heightcut", filename=path, results=False, timeout=30)


# ------------------------------------------------------------------ webhooks
def webhook_secret(settings: Settings) -> str:
    """The ``whsec_`` secret: from the settings, else generated once into the data dir."""
    if settings.webhook_secret:
        return settings.webhook_secret
    path = os.path.join(settings.artifact_store or settings.data_dir, "webhook_secret")
    try:
        with open(path) as fh:
            return fh.read().strip()
    except FileNotFoundError:
        secret = "whsec_" + base64.b64encode(os.urandom(32)).decode()
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w") as fh:
            fh.write(secret + "\n")
        os.chmod(tmp, 0o600)
        try:
            os.link(tmp, path)  # first writer wins
        except FileExistsError:
            pass
        os.unlink(tmp)
        with open(path) as fh:
            return fh.read().strip()


def sign_webhook(secret: str, msg_id: str, timestamp: int, body: bytes) -> dict[str, str]:
    """Standard Webhooks headers (the reference library): ``v1,`` + base64 HMAC-SHA256 over ``id.timestamp.body``."""
    from standardwebhooks.webhooks import Webhook

    when = datetime.datetime.fromtimestamp(timestamp, tz=datetime.UTC)
    return {
        "webhook-id": msg_id,
        "webhook-timestamp": str(timestamp),
        "webhook-signature": Webhook(secret).sign(msg_id, when, body),
    }


# ------------------------------------------------------------ supervision
def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """preexec: the child gets SIGKILL when its supervising thread's process dies.

    Job processes also run at a lower priority (nice 10), so CPU-bound jobs do
    not slow down the API's answers on the same machine.
    """
    with contextlib.suppress(OSError):
        os.nice(10)
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass
    os.setpgrp()


def memory_problem(limit: int) -> dict:
    """The error of a job stopped at its memory limit (deterministic: not retried)."""
    return problem(
        "memory-limit", "Memory limit exceeded", 422,
        f"the job needed more memory than its limit of {describe(limit)} (HEIGHTCUT_MEMORY_BUDGET) and was "
        "stopped; it is not retried, as it would fail again: lower direction_budget or restarts, or raise the budget")


def _kill_group(proc: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:  # pragma: no cover
        pass


def list_artifacts(out_dir: str) -> list[dict]:
    """Every file under ``out_dir`` with media type, size and sha256 (sorted by name)."""
    arts = []
    for root, _dirs, files in os.walk(out_dir):
        for fn in files:
            p = os.path.join(root, fn)
            name = os.path.relpath(p, out_dir).replace(os.sep, "/")
            if name.startswith("_"):
                continue
            ext = os.path.splitext(fn)[1].lower()
            arts.append(
                {
                    "name": name,
                    "media_type": MEDIA_TYPES.get(ext, "application/octet-stream"),
                    "size": os.path.getsize(p),
                    "sha256": sha256_file(p),
                }
            )
    arts.sort(key=lambda a: str(a["name"]))
    return arts


def read_verdict(out_dir: str) -> dict | None:
    """The verdict of a finished job's report.json (manufacturable and reasons), or None."""
    try:
        with open(os.path.join(out_dir, "report.json")) as fh:
            v = json.load(fh)["verdict"]
    except (OSError, ValueError, KeyError):
        return None
    return {"manufacturable": v["manufacturable"], "reasons": v["reasons"]}


def supervise(rt: Runtime, job_id: str) -> str:
    """Run one job attempt in a child process; returns the outcome (for logs and tests)."""
    s, store = rt.settings, rt.store
    claim = _retrying(store.claim, job_id, rt.worker_id)
    if claim is None:
        return "not-claimed"
    job_dir = os.path.join(s.jobs_dir, job_id)
    work = os.path.join(job_dir, f"attempt-{claim.attempt}.tmp")
    out = os.path.join(job_dir, "out")
    for old in glob.glob(os.path.join(job_dir, "attempt-*.tmp")):  # earlier attempts died: we hold the lease
        shutil.rmtree(old, ignore_errors=True)
    os.makedirs(work, exist_ok=True)
    env = dict(os.environ)
    env.update(s.env())
    cmd = [sys.executable, "-m", "app.jobrun", "--job", job_id, "--lease", claim.lease, "--work", work]
    with open(os.path.join(work, "_log.txt"), "wb") as logf:
        proc = subprocess.Popen(cmd, env=env, stdout=logf, stderr=subprocess.STDOUT, preexec_fn=_die_with_parent)
    limit = s.job_memory_bytes

    def over_limit(pss: int) -> None:  # from the watch's thread: stop the whole tree now
        log.warning("job %s holds %s, over its memory limit of %s: killed", job_id, describe(pss), describe(limit))
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)

    watch = MemoryWatch(proc.pid, limit, over_limit).start()
    try:
        return _follow(rt, job_id, claim, proc, work, job_dir, out, watch)
    finally:
        watch.stop()


def _follow(rt: Runtime, job_id: str, claim, proc: subprocess.Popen, work: str, job_dir: str, out: str,
            watch: MemoryWatch) -> str:
    """Heartbeat, cancel and time limit while the attempt runs; then record how it ended."""
    s, store = rt.settings, rt.store
    t0 = time.monotonic()
    next_beat = t0 + s.heartbeat_s
    outcome = None
    while True:
        try:
            rc = proc.wait(timeout=0.2)
            break
        except subprocess.TimeoutExpired:
            pass
        now = time.monotonic()
        if now >= next_beat:
            next_beat = now + s.heartbeat_s
            try:
                ours, cancel = store.heartbeat(job_id, claim.lease)
            except Exception as exc:  # database briefly down: keep the job, try again
                log.warning("heartbeat for %s failed: %s", job_id, exc)
                continue
            if not ours:
                _kill_group(proc)
                shutil.rmtree(work, ignore_errors=True)
                if store.get_job(None, job_id) is None:
                    shutil.rmtree(job_dir, ignore_errors=True)
                return "lease-lost"
            if cancel:
                _kill_group(proc)
                shutil.rmtree(work, ignore_errors=True)
                _retrying(store.finish, job_id, claim.lease, "canceled", message="canceled while running")
                rt.notify(job_id)
                return "canceled"
        if now - t0 > s.job_timeout_s:
            _kill_group(proc)
            shutil.rmtree(work, ignore_errors=True)
            _retrying(
                store.finish,
                job_id,
                claim.lease,
                "failed",
                error=problem(
                    "time-limit",
                    "Time limit exceeded",
                    500,
                    f"the job ran longer than the limit of {s.job_timeout_s:g} s and was stopped",
                ),
            )
            rt.notify(job_id)
            return "timeout"
    err_path = os.path.join(work, "_error.json")
    if watch.exceeded:
        _kill_group(proc)  # workers of the tree may still be exiting
        shutil.rmtree(work, ignore_errors=True)
        _retrying(store.finish, job_id, claim.lease, "failed", error=memory_problem(watch.limit))
        rt.notify(job_id)
        return "memory-limit"
    if rc == 0:
        shutil.rmtree(out, ignore_errors=True)
        os.replace(work, out)  # atomic: all artifacts appear at once
        arts = list_artifacts(out)
        verdict = read_verdict(out)
        if _retrying(store.finish, job_id, claim.lease, "succeeded", artifacts=arts, verdict=verdict,
                     message="done" if verdict is None or verdict["manufacturable"] is not False
                     else "done: NOT MANUFACTURABLE"):
            outcome = "succeeded"
        else:  # lost the lease at the last moment; the new owner redoes it
            outcome = "lease-lost"
    elif rc in (EXIT_INPUT, EXIT_ERROR, EXIT_MEMORY) and os.path.exists(err_path):
        with open(err_path) as fh:
            err = json.load(fh)
        _retrying(store.finish, job_id, claim.lease, "failed", error=err, message=err.get("detail", "failed"))
        outcome = "failed"
    else:
        how = f"signal {-rc}" if rc < 0 else ("database unreachable" if rc == EXIT_TRANSIENT else f"exit code {rc}")
        if claim.attempt < s.max_attempts:
            now_status = _retrying(
                store.requeue,
                job_id,
                claim.lease,
                f"re-queued: job process died ({how}), attempt {claim.attempt}/{s.max_attempts}",
            )
            if now_status == "queued":
                rt.enqueue(job_id)
            outcome = "requeued" if now_status == "queued" else "canceled"
        else:
            _retrying(
                store.finish,
                job_id,
                claim.lease,
                "failed",
                error=problem(
                    "worker-died",
                    "Worker died",
                    500,
                    f"the job process died ({how}) on each of {claim.attempt} attempts",
                ),
            )
            outcome = "failed"
        shutil.rmtree(work, ignore_errors=True)
    if outcome in ("succeeded", "failed", "canceled"):
        rt.notify(job_id)
    return outcome


class _Beat(threading.Thread):
    def __init__(self, rt: Runtime, threads: int):
        super().__init__(daemon=True, name="heightcut-reaper")
        self.rt, self.threads = rt, threads
        self.stop = threading.Event()
        self.started = time.time()

    def run(self) -> None:
        period = max(0.5, min(self.rt.settings.heartbeat_s, self.rt.settings.heartbeat_timeout_s / 4))
        next_sweep = 0.0
        while not self.stop.is_set():
            try:
                self.rt.store.worker_beat(
                    self.rt.worker_id, socket.gethostname(), os.getpid(), self.threads, self.started
                )
                self.rt.reap_once()
                if time.monotonic() >= next_sweep:
                    next_sweep = time.monotonic() + SWEEP_PERIOD_S
                    swept = sweep_leftovers(self.rt.settings, self.rt.store)
                    if any(swept.values()):
                        log.info("removed leftovers: %s", swept)
            except Exception as exc:  # keep reaping after a database outage
                log.warning("reaper: %s", exc)
            self.stop.wait(period)


def run_worker(settings: Settings, threads: int) -> None:
    """Run a Huey consumer with ``threads`` job slots until SIGINT/SIGTERM."""
    rt = Runtime(settings)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    beat = _Beat(rt, threads)
    beat.start()
    consumer = rt.huey.create_consumer(
        workers=max(1, threads),
        worker_type="thread",
        periodic=False,
        initial_delay=0.05,
        backoff=1.5,
        max_delay=0.5,
        check_worker_health=True,
    )
    try:
        consumer.run()
    finally:
        beat.stop.set()
        rt.deliveries.close()
        with contextlib.suppress(Exception):
            rt.store.worker_gone(rt.worker_id)
