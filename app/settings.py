"""Service settings: one frozen dataclass, filled from ``HEIGHTCUT_*`` variables.

Every field can be set by an environment variable named ``HEIGHTCUT_`` plus
the field name in upper case (``HEIGHTCUT_DATA_DIR``, ``HEIGHTCUT_WORKERS``,
...); command-line flags override the environment.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field, fields
from typing import Any

_SIZE_UNITS = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}


def parse_size(text: str, name: str = "size") -> int:
    """Bytes of a size such as ``4G``, ``500M``, ``1.5G`` or ``1048576`` (binary units).

    Raises
    ------
    ValueError
        Naming ``name`` and the expected form.
    """
    t = text.strip().upper().removesuffix("B").removesuffix("I")
    unit = t[-1:] if t[-1:] in _SIZE_UNITS and not t[-1:].isdigit() else ""
    try:
        value = float(t[: len(t) - len(unit)] if unit else t)
    except ValueError:
        raise ValueError(f"{name} must be a size such as 4G or 500M, got {text!r}") from None
    if not (value >= 0 and value < float("inf")):
        raise ValueError(f"{name} must be a size such as 4G or 500M, got {text!r}")
    return int(value * _SIZE_UNITS[unit])


def machine_memory() -> int:
    """Physical memory of this machine, bytes."""
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


@dataclass(frozen=True)
class Settings:
    """Configuration of the API server and its workers.

    Attributes
    ----------
    data_dir : str
        Root of everything the service stores locally: the SQLite job records,
        the SQLite queue, uploaded meshes and job artifacts.
    database_url : str
        SQLAlchemy URL of the job records; empty means SQLite in ``data_dir``.
    queue_url : str
        Queue backend: empty means Huey on SQLite in ``data_dir``;
        ``redis://host:port/db`` means Huey on Redis.
    workers : int
        Job worker threads of ``serve`` (each supervises one job process);
        0 runs the API alone.
    host, port : str, int
        Bind address of ``serve``.
    auth : bool
        Require ``Authorization: Bearer <key>``; ``--no-auth`` turns it off
        (refused on non-loopback addresses).
    max_upload_bytes : int
        Largest accepted upload (default 200 MB), enforced while streaming.
    max_triangles : int
        Largest accepted mesh (default 2,000,000 triangles).
    max_active_jobs : int
        Queued plus running jobs per API key before 429.
    job_workers : int
        CPU worker processes of one job (face sets, restarts); default 2.
    max_directions : int
        Largest ``direction_budget`` a job may ask for (default 1000).
    max_restarts : int
        Largest ``restarts`` a job may ask for (default 16).
    max_mesh_bytes : int
        Stored uploads per API key, bytes (default 2 GB); a new upload beyond
        it is refused with 413 until meshes are deleted.
    memory_budget : str
        Memory of one job: its process and the restart workers it starts
        together (``4G``, ``500M``, plain bytes); empty: 80% of the machine's
        memory over the job slots (``workers``). A job estimated to need more
        is refused (at submission and again once its face sets exist); a job
        that holds more is stopped (:class:`app.memory.MemoryWatch`). Neither
        is retried: it would fail again.
    memory_estimate_factor : float
        Factor on the memory estimates before they are held against the
        budget (default 1; above 1 refuses earlier, 0 refuses nothing and
        leaves the budget to the running job's watch), in [0, 10].
    public_base_url : str
        The API's address as its clients reach it (``https://api.example.com``);
        webhook payloads then carry absolute URLs. Empty: relative ones.
    callback_threads : int
        Threads per process that deliver callbacks, apart from the job threads
        (default 4), so a slow endpoint delays only other callbacks.
    job_timeout_s : float
        Wall-clock limit of one job attempt, seconds.
    heartbeat_s : float
        How often a worker renews a running job's lease, seconds.
    heartbeat_timeout_s : float
        A running job whose lease is older than this is taken as dead and
        re-queued, seconds.
    max_attempts : int
        Attempts per job (first run plus re-runs after a worker died).
    webhook_secret : str
        ``whsec_<base64>`` secret for callback signatures; empty means one is
        generated once and kept in ``data_dir/webhook_secret``.
    callback_allow : str
        Comma-separated addresses or CIDR networks that callbacks may reach
        although they are internal (loopback, private, link-local); default
        none (:mod:`app.callbacks`).
    parse_timeout_s : float
        Seconds an upload's parse may take (default 120).
    parse_memory_bytes : int
        Address space of an upload's parse process (default 3 GiB, CHANGELOG: a 1.3M-triangle STL parses
        within it, not within 1 GiB).
    auth_cache_s : float
        How long the API trusts a key lookup, seconds (a revoked key stops
        working within this time; 0 looks every request up).
    artifact_store : str
        Directory of job artifacts (shared by all machines in distributed
        mode); empty means ``data_dir/jobs``.
    """

    data_dir: str = "heightcut-data"
    database_url: str = ""
    queue_url: str = ""
    workers: int = 1
    host: str = "127.0.0.1"
    port: int = 8000
    auth: bool = True
    max_upload_bytes: int = 200 * 1024 * 1024
    max_triangles: int = 2_000_000
    max_active_jobs: int = 4
    job_workers: int = 2
    max_directions: int = 1000
    max_restarts: int = 16
    max_mesh_bytes: int = 2_000_000_000
    callback_threads: int = 4
    public_base_url: str = ""
    memory_budget: str = ""
    memory_estimate_factor: float = 1.0
    job_timeout_s: float = 3600.0
    heartbeat_s: float = 2.0
    heartbeat_timeout_s: float = 30.0
    max_attempts: int = 3
    webhook_secret: str = ""
    callback_allow: str = ""
    parse_timeout_s: float = 120.0
    parse_memory_bytes: int = 3 << 30
    artifact_store: str = ""
    auth_cache_s: float = 5.0
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_env(cls, environ: dict[str, str] | None = None, **overrides: Any) -> Settings:
        """Settings from ``HEIGHTCUT_*`` variables, then ``overrides`` (None is skipped).

        Raises
        ------
        ValueError
            A variable that does not parse as its field's type.
        """
        env = os.environ if environ is None else environ
        values: dict[str, Any] = {}
        for f in fields(cls):
            if f.name == "extra":
                continue
            raw = env.get(f"HEIGHTCUT_{f.name.upper()}")
            if raw is None:
                continue
            typ = type(f.default)
            try:
                if typ is bool:
                    if raw.lower() not in ("1", "0", "true", "false", "yes", "no"):
                        raise ValueError
                    values[f.name] = raw.lower() in ("1", "true", "yes")
                else:
                    values[f.name] = typ(raw)  # type: ignore[misc]  # the field types are int/float/str
            except ValueError:
                raise ValueError(
                    f"HEIGHTCUT_{f.name.upper()} must be a {typ.__name__}, got {raw!r}"
                ) from None
        values.update({k: v for k, v in overrides.items() if v is not None})
        s = cls(**values)
        s.validate()
        return s

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first out-of-range field."""
        checks = [
            ("workers", self.workers >= 0, ">= 0"),
            ("port", 0 <= self.port <= 65535, "in [0, 65535]"),
            ("max_upload_bytes", self.max_upload_bytes > 0, "> 0"),
            ("max_triangles", self.max_triangles >= 4, ">= 4"),
            ("max_active_jobs", self.max_active_jobs >= 1, ">= 1"),
            ("job_workers", 1 <= self.job_workers <= 64, "in [1, 64]"),
            ("max_directions", 6 <= self.max_directions <= 5000, "in [6, 5000]"),
            ("max_restarts", 1 <= self.max_restarts <= 64, "in [1, 64]"),
            ("max_mesh_bytes", self.max_mesh_bytes > 0, "> 0"),
            ("callback_threads", 1 <= self.callback_threads <= 64, "in [1, 64]"),
            ("job_timeout_s", self.job_timeout_s > 0, "> 0"),
            ("heartbeat_s", self.heartbeat_s > 0, "> 0"),
            ("heartbeat_timeout_s", self.heartbeat_timeout_s > 2 * self.heartbeat_s, "> 2 * heartbeat_s"),
            ("max_attempts", self.max_attempts >= 1, ">= 1"),
            ("auth_cache_s", self.auth_cache_s >= 0, ">= 0"),
            ("parse_timeout_s", self.parse_timeout_s > 0, "> 0"),
            ("parse_memory_bytes", self.parse_memory_bytes >= 64 << 20, ">= 64 MiB"),
            ("memory_estimate_factor", 0 <= self.memory_estimate_factor <= 10, "in [0, 10]"),
        ]
        from app.callbacks import allow_list

        try:
            allow_list(self.callback_allow)
        except ValueError:
            raise ValueError(
                f"setting callback_allow must be addresses or networks, got {self.callback_allow!r}"
            ) from None
        parse_size(self.memory_budget or "0", "memory_budget")
        if self.public_base_url and not self.public_base_url.startswith(("http://", "https://")):
            raise ValueError(f"setting public_base_url must be an http(s) URL, got {self.public_base_url!r}")
        for name, ok, want in checks:
            if not ok:
                raise ValueError(f"setting {name} must be {want}, got {getattr(self, name)!r}")

    def replace(self, **kw: Any) -> Settings:
        return dataclasses.replace(self, **kw)

    @property
    def job_memory_bytes(self) -> int:
        """The memory budget of one job process, bytes (see ``memory_budget``)."""
        if self.memory_budget:
            return parse_size(self.memory_budget, "memory_budget")
        return int(0.8 * machine_memory() / max(1, self.workers))

    @property
    def estimate_budget_bytes(self) -> int:
        """What a job's memory estimate is held against: the budget over
        ``memory_estimate_factor`` (0: no estimate is refused)."""
        f = self.memory_estimate_factor
        return 0 if f == 0 else int(self.job_memory_bytes / f)

    @property
    def db_url(self) -> str:
        return self.database_url or f"sqlite:///{os.path.abspath(os.path.join(self.data_dir, 'heightcut.db'))}"

    @property
    def jobs_dir(self) -> str:
        return os.path.abspath(self.artifact_store or os.path.join(self.data_dir, "jobs"))

    @property
    def meshes_dir(self) -> str:
        return os.path.abspath(os.path.join(self.artifact_store or self.data_dir, "meshes"))

    def env(self) -> dict[str, str]:
        """These settings as ``HEIGHTCUT_*`` variables (for child processes)."""
        out = {}
        for f in fields(self):
            if f.name == "extra":
                continue
            v = getattr(self, f.name)
            out[f"HEIGHTCUT_{f.name.upper()}"] = ("1" if v else "0") if isinstance(v, bool) else str(v)
        return out
