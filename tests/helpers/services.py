"""Private PostgreSQL and Redis servers for the distributed-mode tests.

Each test run starts its own PostgreSQL cluster (initdb in a temporary
directory, a free port, fsync off) and its own redis-server, so tests can stop
and restart them without touching the machine's shared services. On a machine
without the binaries, `.ci/run` installs them from the distribution's packages;
tests skip with a clear reason if they are still missing.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import subprocess
import tempfile
import time

from helpers.live_server import free_port


def _pg_bindir() -> str | None:
    dirs = sorted(glob.glob("/usr/lib/postgresql/*/bin"), key=lambda p: int(p.split("/")[-2]))
    for d in reversed(dirs):
        if os.path.exists(os.path.join(d, "initdb")):
            return d
    return None


def have_postgres() -> bool:
    return _pg_bindir() is not None


def have_redis() -> bool:
    return shutil.which("redis-server") is not None


class PrivatePostgres:
    def __init__(self):
        self.bindir = _pg_bindir()
        self.root = tempfile.mkdtemp(prefix="hc-pg-", dir="/tmp")
        self.datadir = os.path.join(self.root, "data")
        self.port = free_port()
        self.as_user: list[str] = []
        if os.geteuid() == 0:  # postgres refuses to run as root
            pw = pwd.getpwnam("postgres")
            os.chown(self.root, pw.pw_uid, pw.pw_gid)
            self.as_user = ["runuser", "-u", "postgres", "--"]
        os.chmod(self.root, 0o755)
        subprocess.run(
            self.as_user + [f"{self.bindir}/initdb", "-D", self.datadir, "-A", "trust", "-U", "postgres", "--no-sync"],
            check=True, capture_output=True,
        )

    @property
    def url(self) -> str:
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/postgres"

    def start(self) -> None:
        opts = f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200"
        subprocess.run(
            self.as_user + [f"{self.bindir}/pg_ctl", "-D", self.datadir, "-o", opts, "-l",
                            os.path.join(self.root, "log"), "-w", "start"],
            check=True, capture_output=True,
        )

    def stop(self) -> None:
        subprocess.run(self.as_user + [f"{self.bindir}/pg_ctl", "-D", self.datadir, "-m", "fast", "-w", "stop"],
                       capture_output=True)

    def destroy(self) -> None:
        self.stop()
        shutil.rmtree(self.root, ignore_errors=True)


class PrivateRedis:
    def __init__(self):
        self.port = free_port()
        self.proc = subprocess.Popen(
            ["redis-server", "--port", str(self.port), "--bind", "127.0.0.1", "--save", "", "--appendonly", "no"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        import redis

        r = redis.Redis(port=self.port)
        for _ in range(100):
            try:
                r.ping()
                return
            except redis.ConnectionError:
                time.sleep(0.05)
        raise RuntimeError("redis-server did not start")

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def destroy(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=10)
