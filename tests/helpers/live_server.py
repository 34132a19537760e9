"""A live ``heightcut serve`` in a subprocess, for end-to-end tests over real HTTP."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


FAST_ENV = {
    "HEIGHTCUT_HEARTBEAT_S": "0.5",
    "HEIGHTCUT_HEARTBEAT_TIMEOUT_S": "3",
}


class LiveServer:
    """``heightcut serve`` in its own process group (so a test can kill -9 all of it)."""

    def __init__(self, data_dir: str, workers: int = 1, env: dict | None = None, no_workers: bool = False):
        self.data_dir = data_dir
        self.workers = workers
        self.no_workers = no_workers
        self.env = {**os.environ, **FAST_ENV, **(env or {})}
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None
        self.log_path = os.path.join(data_dir, f"serve-{self.port}.log")

    def create_key(self, name: str = "test") -> str:
        out = subprocess.run(
            [sys.executable, "-m", "app.cli", "keys", "create", "--data-dir", self.data_dir, "--name", name],
            capture_output=True,
            text=True,
            check=True,
            env=self.env,
        )
        return out.stdout.strip().splitlines()[-1]

    def start(self, timeout: float = 30.0) -> LiveServer:
        cmd = [
            sys.executable,
            "-m",
            "app.cli",
            "serve",
            "--data-dir",
            self.data_dir,
            "--port",
            str(self.port),
            "--log-level",
            "warning",
        ]
        cmd += ["--no-workers"] if self.no_workers else ["--workers", str(self.workers)]
        self.log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(
            cmd, env=self.env, stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True
        )
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited: {open(self.log_path).read()[-2000:]}")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError("server did not come up")

    def kill9(self) -> None:
        """SIGKILL the whole process group: server, worker, job processes."""
        if self.proc is not None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)
            self.proc = None

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=15)
        self.kill9()
        if getattr(self, "log", None):
            self.log.close()


def wait_for(
    client: httpx.Client,
    job_id: str,
    statuses=("succeeded", "failed", "canceled"),
    timeout: float = 240.0,
    seen_stages: list | None = None,
) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        j = client.get(f"/v1/jobs/{job_id}").json()
        if seen_stages is not None and (
            not seen_stages or seen_stages[-1] != (j["progress"]["stage"], j["progress"]["percent"])
        ):
            seen_stages.append((j["progress"]["stage"], j["progress"]["percent"]))
        if j["status"] in statuses:
            return j
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} still {j['status']} after {timeout} s: {j['progress']}")


def job_pids(job_id: str) -> list[int]:
    out = subprocess.run(["pgrep", "-f", f"app.jobrun --job {job_id}"], capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


class WorkerProc:
    """``heightcut worker`` in its own process group."""

    def __init__(self, data_dir: str, env: dict, threads: int = 1):
        os.makedirs(data_dir, exist_ok=True)
        self.data_dir = data_dir
        self.log = open(os.path.join(data_dir, f"worker-{time.monotonic_ns()}.log"), "ab")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "worker", "--data-dir", data_dir, "--threads", str(threads)],
            env={**os.environ, **FAST_ENV, **env},
            stdout=self.log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def kill9(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=10)
        self.kill9()
        self.log.close()
