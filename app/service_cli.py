"""``heightcut serve | worker | keys | openapi``.

``serve`` runs the API under uvicorn in this process and the job worker (a
Huey consumer, :func:`app.worker.run_worker`) in a child process that is
restarted if it dies and killed with the server (PR_SET_PDEATHSIG).
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import signal
import subprocess
import sys
import threading
import time

from app.settings import Settings


def _fail(msg: str) -> int:
    sys.stderr.write(f"heightcut: error: {msg}\n")
    return 2


def _is_loopback(host: str) -> bool:
    if host in ("localhost",):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _settings(ns, **kw) -> Settings:
    return Settings.from_env(data_dir=getattr(ns, "data_dir", None), **kw)


#: Files the service creates (database, uploads, artifacts, secrets) are the service user's alone.
SERVICE_UMASK = 0o077


def dispatch(ns) -> int:
    if ns.cmd != "openapi":
        os.umask(SERVICE_UMASK)
    try:
        if ns.cmd == "openapi":
            return _openapi(ns)
        if ns.cmd == "keys":
            return _keys(ns)
        if ns.cmd == "webhook-secret":
            from app.worker import webhook_secret

            s = _settings(ns)
            os.makedirs(s.artifact_store or s.data_dir, exist_ok=True)
            sys.stdout.write(webhook_secret(s) + "\n")
            return 0
        if ns.cmd == "worker":
            s = _settings(ns)
            from app.worker import run_worker

            run_worker(s, ns.threads if ns.threads is not None else max(1, s.workers))
            return 0
        if ns.cmd == "serve":
            return _serve(ns)
    except ValueError as exc:
        return _fail(str(exc))
    return _fail(f"unknown command {ns.cmd}")


def _openapi(ns) -> int:
    import tempfile

    from app.api import create_app, write_openapi

    with tempfile.TemporaryDirectory() as d:
        text = write_openapi(create_app(Settings(data_dir=d)))
    if ns.out:
        with open(ns.out, "w") as fh:
            fh.write(text)
    else:
        sys.stdout.write(text)
    return 0


def _keys(ns) -> int:
    from app.db import Store

    s = _settings(ns)
    if ns.keys_cmd != "create" and not s.database_url and not os.path.exists(s.db_url.split("///", 1)[1]):
        return _fail(f"no heightcut database in {s.data_dir} (create a key there first, or give --data-dir)")
    store = Store(s.db_url)
    store.create_schema()
    if ns.keys_cmd == "create":
        kid, key = store.create_key(ns.name)
        sys.stderr.write(f"created key {kid} ({ns.name}); it is shown once, store it now:\n")
        sys.stdout.write(key + "\n")
        return 0
    if ns.keys_cmd == "revoke":
        if not store.revoke_key(ns.key_id):
            return _fail(f"no active key {ns.key_id}")
        sys.stdout.write(f"revoked {ns.key_id}\n")
        return 0
    for k in store.list_keys():
        state = "revoked" if k["revoked_at"] else "active"
        sys.stdout.write(
            f"{k['id']}\t{k['name']}\t{state}\t{time.strftime('%Y-%m-%d %H:%M', time.gmtime(k['created_at']))}\n"
        )
    return 0


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    import ctypes

    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGTERM)


class _WorkerKeeper(threading.Thread):
    """Runs ``heightcut worker`` as a child, restarting it if it exits."""

    def __init__(self, settings: Settings, threads: int):
        super().__init__(daemon=True, name="heightcut-worker-keeper")
        self.settings, self.threads = settings, threads
        self.stop = threading.Event()
        self.proc: subprocess.Popen | None = None

    def run(self) -> None:
        env = dict(os.environ)
        env.update(self.settings.env())
        while not self.stop.is_set():
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "app.cli", "worker", "--threads", str(self.threads)],
                env=env,
                preexec_fn=_die_with_parent,
            )
            while self.proc.poll() is None and not self.stop.is_set():
                self.stop.wait(0.5)
            if not self.stop.is_set():
                sys.stderr.write(f"heightcut: worker exited with {self.proc.returncode}; restarting\n")
                self.stop.wait(1.0)

    def shutdown(self) -> None:
        self.stop.set()
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def _serve(ns) -> int:
    import uvicorn

    s = _settings(
        ns,
        host=ns.host,
        port=ns.port,
        workers=0 if ns.no_workers else ns.workers,
        auth=False if ns.no_auth else None,
    )
    if not s.auth and not _is_loopback(s.host):
        return _fail(
            f"--no-auth is only allowed on loopback addresses, not {s.host}; create a key with `heightcut keys create`"
        )
    from app.api import create_app
    from app.db import Store

    os.makedirs(s.data_dir, exist_ok=True)
    from app.worker import webhook_secret

    os.makedirs(s.artifact_store or s.data_dir, exist_ok=True)
    webhook_secret(s)  # exists from the start, so `heightcut webhook-secret` shows it before any delivery
    if s.auth:
        st = Store(s.db_url)
        st.create_schema()
        if not any(k["revoked_at"] is None for k in st.list_keys()):
            sys.stderr.write(
                f"heightcut: no API keys yet; create one with `heightcut keys create --data-dir {s.data_dir}`\n"
            )
    app = create_app(s)
    keeper = None
    if s.workers > 0:
        keeper = _WorkerKeeper(s, s.workers)
        keeper.start()
    try:
        uvicorn.run(app, host=s.host, port=s.port, log_level=ns.log_level, timeout_graceful_shutdown=5)
    finally:
        if keeper is not None:
            keeper.shutdown()
    return 0
