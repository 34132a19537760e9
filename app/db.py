"""Job records: API keys, meshes, jobs, idempotency keys, worker heartbeats.

One data layer over SQLAlchemy Core, so the embedded mode (SQLite in the data
directory, WAL journal) and the distributed mode (PostgreSQL) share the schema
and every query. Times are seconds since the epoch (float); JSON columns hold
text.

Job life cycle::

    queued --claim--> running --finish--> succeeded | failed | canceled
      ^                  |
      +---- requeue -----+   (worker died: lease expired, attempts left)

A claim takes a lease (random token); every later write by that worker
(heartbeat, progress, finish) names the token, so a worker whose lease was
taken over can no longer change the job.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import sqlalchemy as sa
from sqlalchemy import event

metadata = sa.MetaData()

api_keys = sa.Table(
    "api_keys",
    metadata,
    sa.Column("id", sa.String(40), primary_key=True),
    sa.Column("name", sa.String(200), nullable=False),
    sa.Column("key_hash", sa.String(64), nullable=False, unique=True),
    sa.Column("created_at", sa.Float, nullable=False),
    sa.Column("revoked_at", sa.Float),
)

meshes = sa.Table(
    "meshes",
    metadata,
    sa.Column("id", sa.String(40), primary_key=True),
    sa.Column("owner", sa.String(40), nullable=False, index=True),
    sa.Column("sha256", sa.String(64), nullable=False),
    sa.Column("format", sa.String(16), nullable=False),
    sa.Column("size_bytes", sa.BigInteger, nullable=False),
    sa.Column("summary", sa.Text, nullable=False),
    sa.Column("path", sa.Text, nullable=False),
    sa.Column("created_at", sa.Float, nullable=False),
    sa.Index("ix_meshes_owner_sha256", "owner", "sha256"),
)

jobs = sa.Table(
    "jobs",
    metadata,
    sa.Column("id", sa.String(40), primary_key=True),
    sa.Column("owner", sa.String(40), nullable=False),
    sa.Column("mesh_id", sa.String(40), nullable=False),
    sa.Column("params", sa.Text, nullable=False),
    sa.Column("status", sa.String(16), nullable=False),
    sa.Column("stage", sa.String(32)),
    sa.Column("percent", sa.Float, nullable=False, default=0.0),
    sa.Column("message", sa.Text),
    sa.Column("progress_at", sa.Float),
    sa.Column("created_at", sa.Float, nullable=False),
    sa.Column("enqueued_at", sa.Float),
    sa.Column("started_at", sa.Float),
    sa.Column("finished_at", sa.Float),
    sa.Column("updated_at", sa.Float, nullable=False),
    sa.Column("error", sa.Text),
    sa.Column("artifacts", sa.Text),
    sa.Column("attempts", sa.Integer, nullable=False, default=0),
    sa.Column("lease", sa.String(40)),
    sa.Column("lease_worker", sa.String(80)),
    sa.Column("heartbeat_at", sa.Float),
    sa.Column("cancel_requested", sa.Boolean, nullable=False, default=False),
    sa.Column("callback_url", sa.Text),
    sa.Column("callback_status", sa.String(32)),
    # when the last callback attempt started (deliveries left pending by a dead process are retried)
    sa.Column("callback_at", sa.Float),
    sa.Column("from_job", sa.String(40)),
    # the result's verdict (report.json["verdict"] without its measurements), JSON
    sa.Column("verdict", sa.Text),
    sa.Index("ix_jobs_owner_created", "owner", "created_at", "id"),
    sa.Index("ix_jobs_status", "status"),
)

idempotency_rows = sa.Table(
    "idempotency",
    metadata,
    sa.Column("owner", sa.String(40), primary_key=True),
    sa.Column("key", sa.String(200), primary_key=True),
    sa.Column("body_hash", sa.String(64), nullable=False),
    sa.Column("status_code", sa.Integer, nullable=False),
    sa.Column("response", sa.Text, nullable=False),
    sa.Column("created_at", sa.Float, nullable=False),
    # the job this key created (NULL on rows written before migration 0003)
    sa.Column("job_id", sa.String(40)),
)

workers = sa.Table(
    "workers",
    metadata,
    sa.Column("id", sa.String(80), primary_key=True),
    sa.Column("host", sa.String(200), nullable=False),
    sa.Column("pid", sa.Integer, nullable=False),
    sa.Column("threads", sa.Integer, nullable=False),
    sa.Column("started_at", sa.Float, nullable=False),
    sa.Column("heartbeat_at", sa.Float, nullable=False),
)

TERMINAL = ("succeeded", "failed", "canceled")
ACTIVE = ("queued", "running")


def hash_key(key: str) -> str:
    """sha256 hex of an API key (keys are 256-bit random, so no slow hash is needed)."""
    return hashlib.sha256(key.encode()).hexdigest()


@dataclass(frozen=True)
class Claim:
    """A job taken by a worker: the lease token and the attempt number (1-based)."""

    job: dict
    lease: str
    attempt: int


class DatabaseUnavailable(RuntimeError):
    """The job database cannot be reached (the API answers 503)."""


class TooManyActive(RuntimeError):
    """The owner already has ``limit`` queued or running jobs (the API answers 429)."""

    def __init__(self, limit: int):
        super().__init__(f"this key already has {limit} queued or running jobs (the limit)")
        self.limit = limit


@dataclass(frozen=True)
class Creation:
    """The outcome of :meth:`Store.create_job`.

    Attributes
    ----------
    job : dict
        The job record: the new one, or the one the idempotency key created first.
    created : bool
        False when an earlier request with the same idempotency key created ``job``.
    replay : dict or None
        That earlier request's stored row (``body_hash``, ``status_code``, ``response``).
    """

    job: dict
    created: bool
    replay: dict | None = None


MIGRATIONS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "migrations")
_ADVISORY_LOCK = 0x4843_7574  # "HCut"


def migrate(engine: sa.Engine) -> None:
    """Run the Alembic migrations up to head under a cross-process lock.

    PostgreSQL: a session advisory lock; SQLite: an flock beside the file.
    """
    from alembic import command
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", MIGRATIONS)
    if engine.dialect.name == "postgresql":
        with engine.connect() as conn:
            conn.execute(sa.text("SELECT pg_advisory_lock(:k)"), {"k": _ADVISORY_LOCK})
            conn.commit()
            try:
                with conn.begin():
                    cfg.attributes["connection"] = conn
                    command.upgrade(cfg, "head")
            finally:
                conn.execute(sa.text("SELECT pg_advisory_unlock(:k)"), {"k": _ADVISORY_LOCK})
                conn.commit()
        return
    import fcntl

    path = engine.url.database or ""
    lock_path = (path + ".migrate.lock") if path and path != ":memory:" else None
    fh = open(lock_path, "w") if lock_path else None
    try:
        if fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
        with engine.begin() as conn:
            cfg.attributes["connection"] = conn
            command.upgrade(cfg, "head")
    finally:
        if fh:
            fh.close()


class Store:
    """All reads and writes of job records.

    Parameters
    ----------
    url : str
        SQLAlchemy URL (``sqlite:////abs/path.db`` or ``postgresql+psycopg://...``).
    """

    def __init__(self, url: str):
        self.url = url
        self.sqlite = url.startswith("sqlite")
        kw: dict[str, Any] = {"future": True}
        if self.sqlite:
            path = url.split("///", 1)[1]
            os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
            kw["connect_args"] = {"timeout": 30, "check_same_thread": False}
        else:
            kw.update(
                pool_pre_ping=True, pool_size=5, max_overflow=20, pool_timeout=5, connect_args={"connect_timeout": 5}
            )
        self.engine = sa.create_engine(url, **kw)
        if self.sqlite:

            @event.listens_for(self.engine, "connect")
            def _pragmas(dbapi_conn, _rec):  # pragma: no cover - trivial
                cur = dbapi_conn.cursor()
                cur.execute("PRAGMA journal_mode=WAL")
                cur.execute("PRAGMA synchronous=NORMAL")
                cur.execute("PRAGMA busy_timeout=30000")
                cur.close()

    def create_schema(self) -> None:
        """Bring the schema to the newest migration (idempotent, safe from many processes)."""
        migrate(self.engine)

    def _tx(self):
        try:
            return self.engine.begin()
        except sa.exc.OperationalError as exc:  # pragma: no cover - depends on the server
            raise DatabaseUnavailable(str(exc).splitlines()[0]) from None

    def ping(self) -> None:
        """Raise :class:`DatabaseUnavailable` if the database does not answer."""
        try:
            with self.engine.connect() as c:
                c.execute(sa.text("SELECT 1"))
        except sa.exc.SQLAlchemyError as exc:
            raise DatabaseUnavailable(str(exc).splitlines()[0]) from None

    # ---------------------------------------------------------------- keys
    def create_key(self, name: str) -> tuple[str, str]:
        """Create an API key; returns ``(key_id, key)``. Only the hash is stored."""
        key = "hck_" + secrets.token_urlsafe(32)
        kid = "key_" + secrets.token_hex(6)
        with self._tx() as c:
            c.execute(api_keys.insert().values(id=kid, name=name, key_hash=hash_key(key), created_at=time.time()))
        return kid, key

    def revoke_key(self, kid: str) -> bool:
        with self._tx() as c:
            r = c.execute(
                api_keys.update()
                .where(api_keys.c.id == kid, api_keys.c.revoked_at.is_(None))
                .values(revoked_at=time.time())
            )
        return r.rowcount == 1

    def list_keys(self) -> list[dict]:
        with self.engine.connect() as c:
            rows = c.execute(api_keys.select().order_by(api_keys.c.created_at)).mappings().all()
        return [{k: v for k, v in r.items() if k != "key_hash"} for r in rows]

    def key_owner(self, key: str) -> str | None:
        """The key id of a valid (not revoked) key, else None."""
        with self.engine.connect() as c:
            r = c.execute(
                sa.select(api_keys.c.id).where(api_keys.c.key_hash == hash_key(key), api_keys.c.revoked_at.is_(None))
            ).first()
        return r[0] if r else None

    # -------------------------------------------------------------- meshes
    def add_mesh(self, owner: str, sha256: str, fmt: str, size: int, summary: dict, path: str, mesh_id: str) -> dict:
        row = {
            "id": mesh_id,
            "owner": owner,
            "sha256": sha256,
            "format": fmt,
            "size_bytes": size,
            "summary": json.dumps(summary),
            "path": path,
            "created_at": time.time(),
        }
        with self._tx() as c:
            c.execute(meshes.insert().values(**row))
        return row

    def get_mesh(self, owner: str | None, mesh_id: str) -> dict | None:
        q = meshes.select().where(meshes.c.id == mesh_id)
        if owner is not None:
            q = q.where(meshes.c.owner == owner)
        with self.engine.connect() as c:
            r = c.execute(q).mappings().first()
        return dict(r) if r else None

    def find_mesh(self, owner: str, sha256: str) -> dict | None:
        """The owner's earliest mesh uploaded with these bytes, or None."""
        q = meshes.select().where(meshes.c.owner == owner, meshes.c.sha256 == sha256).order_by(meshes.c.created_at)
        with self.engine.connect() as c:
            r = c.execute(q.limit(1)).mappings().first()
        return dict(r) if r else None

    def mesh_bytes(self, owner: str) -> int:
        """Bytes of the owner's stored uploads."""
        with self.engine.connect() as c:
            return int(c.execute(sa.select(sa.func.coalesce(sa.func.sum(meshes.c.size_bytes), 0))
                                 .where(meshes.c.owner == owner)).scalar_one())

    def delete_mesh(self, owner: str, mesh_id: str) -> dict | str | None:
        """Delete the owner's mesh record: the row, ``"in-use"`` while a queued or
        running job uses it (nothing deleted), or None when there is none."""
        with self._tx() as c:
            r = c.execute(meshes.select().where(meshes.c.id == mesh_id, meshes.c.owner == owner)).mappings().first()
            if r is None:
                return None
            busy = c.execute(sa.select(sa.func.count()).select_from(jobs).where(
                jobs.c.mesh_id == mesh_id, jobs.c.status.in_(ACTIVE))).scalar_one()
            if busy:
                return "in-use"
            c.execute(meshes.delete().where(meshes.c.id == mesh_id))
        return dict(r)

    # ---------------------------------------------------------------- jobs
    def _lock_owner(self, c: sa.Connection, owner: str) -> None:
        """Serialise job creation per owner until the transaction ends.

        PostgreSQL: a transaction advisory lock on the owner; SQLite: the
        database's write lock, taken before the first read (``BEGIN IMMEDIATE``),
        so the count and the insert see the same jobs.
        """
        if self.sqlite:
            c.exec_driver_sql("BEGIN IMMEDIATE")
        else:
            k = int.from_bytes(hashlib.sha256(owner.encode()).digest()[:8], "big", signed=True)
            c.execute(sa.text("SELECT pg_advisory_xact_lock(:k)"), {"k": k})

    def create_job(
        self,
        owner: str,
        mesh_id: str,
        params: dict,
        callback_url: str | None,
        from_job: str | None = None,
        *,
        max_active: int | None = None,
        idempotency: tuple[str, str] | None = None,
        render: Callable[[dict], dict] | None = None,
    ) -> Creation:
        """Record a queued job, atomically with the owner's quota and idempotency key.

        Parameters
        ----------
        max_active : int, optional
            Refuse (:class:`TooManyActive`) when the owner has this many queued
            or running jobs; the count and the insert are one transaction under
            a per-owner lock, so concurrent requests cannot exceed it.
        idempotency : (key, body_hash), optional
            When a job was created under this key before, nothing is created and
            that job is returned with its stored response; otherwise the key is
            stored with ``render(job)`` as its response, in the same transaction.
        render : callable, optional
            The response body of a job record (for the idempotency row).
        """
        now = time.time()
        row: dict[str, Any] = {c.name: None for c in jobs.c}
        row.update(
            id="job_" + uuid.uuid4().hex, owner=owner, mesh_id=mesh_id, params=json.dumps(params), status="queued",
            stage="queued", percent=0.0, message="waiting for a worker", progress_at=now, created_at=now,
            enqueued_at=now, updated_at=now, attempts=0, cancel_requested=False, callback_url=callback_url,
            from_job=from_job,
        )
        with self._tx() as c:
            self._lock_owner(c, owner)
            if idempotency is not None:
                prev = c.execute(idempotency_rows.select().where(
                    idempotency_rows.c.owner == owner, idempotency_rows.c.key == idempotency[0])).mappings().first()
                if prev is not None:
                    job = c.execute(jobs.select().where(jobs.c.id == prev["job_id"])).mappings().first()
                    return Creation(job=dict(job) if job else {}, created=False, replay=dict(prev))
            if max_active is not None:
                n = c.execute(sa.select(sa.func.count()).select_from(jobs).where(
                    jobs.c.owner == owner, jobs.c.status.in_(ACTIVE))).scalar_one()
                if n >= max_active:
                    raise TooManyActive(max_active)
            c.execute(jobs.insert().values(**{k: v for k, v in row.items() if v is not None}))
            if idempotency is not None:
                c.execute(idempotency_rows.insert().values(
                    owner=owner, key=idempotency[0], body_hash=idempotency[1], status_code=202,
                    response=json.dumps(render(row) if render else {}), created_at=now, job_id=row["id"]))
        return Creation(job=row, created=True)

    def get_job(self, owner: str | None, job_id: str) -> dict | None:
        q = jobs.select().where(jobs.c.id == job_id)
        if owner is not None:
            q = q.where(jobs.c.owner == owner)
        with self.engine.connect() as c:
            r = c.execute(q).mappings().first()
        return dict(r) if r else None

    def list_jobs(self, owner: str, status: str | None, after: tuple[float, str] | None, limit: int) -> list[dict]:
        """Jobs of ``owner`` newest first; ``after`` is the (created_at, id) of the last row seen."""
        q = jobs.select().where(jobs.c.owner == owner)
        if status:
            q = q.where(jobs.c.status == status)
        if after is not None:
            t, jid = after
            q = q.where(sa.or_(jobs.c.created_at < t, sa.and_(jobs.c.created_at == t, jobs.c.id < jid)))
        q = q.order_by(jobs.c.created_at.desc(), jobs.c.id.desc()).limit(limit)
        with self.engine.connect() as c:
            return [dict(r) for r in c.execute(q).mappings().all()]

    def delete_job(self, owner: str, job_id: str) -> dict | None:
        with self._tx() as c:
            r = c.execute(jobs.select().where(jobs.c.id == job_id, jobs.c.owner == owner)).mappings().first()
            if r is None:
                return None
            c.execute(jobs.delete().where(jobs.c.id == job_id))
        return dict(r)

    def request_cancel(self, owner: str, job_id: str) -> dict | None:
        """Cancel a queued job at once; flag a running one for its worker. Returns the job after."""
        now = time.time()
        with self._tx() as c:
            c.execute(
                jobs.update()
                .where(jobs.c.id == job_id, jobs.c.owner == owner, jobs.c.status == "queued")
                .values(
                    status="canceled",
                    finished_at=now,
                    updated_at=now,
                    stage="canceled",
                    message="canceled while queued",
                    cancel_requested=True,
                    # delivered by a worker's reaper (the API does not post callbacks)
                    callback_status=sa.case((jobs.c.callback_url.is_not(None), "pending"), else_=None),
                )
            )
            c.execute(
                jobs.update()
                .where(jobs.c.id == job_id, jobs.c.owner == owner, jobs.c.status == "running")
                .values(cancel_requested=True, updated_at=now, message="cancel requested")
            )
        return self.get_job(owner, job_id)

    def claim(self, job_id: str, worker: str) -> Claim | None:
        """Take a queued job (atomic: of two workers at most one wins)."""
        lease = secrets.token_hex(16)
        now = time.time()
        with self._tx() as c:
            r = c.execute(
                jobs.update()
                .where(jobs.c.id == job_id, jobs.c.status == "queued", jobs.c.cancel_requested.is_(False))
                .values(
                    status="running",
                    lease=lease,
                    lease_worker=worker,
                    heartbeat_at=now,
                    attempts=jobs.c.attempts + 1,
                    started_at=sa.func.coalesce(jobs.c.started_at, now),
                    updated_at=now,
                    stage="starting",
                    percent=0.0,
                    message="starting",
                    progress_at=now,
                )
            )
        if r.rowcount != 1:
            return None
        job = self.get_job(None, job_id)
        if job is None or job["lease"] != lease:
            return None
        return Claim(job=job, lease=lease, attempt=int(job["attempts"]))

    def heartbeat(self, job_id: str, lease: str) -> tuple[bool, bool]:
        """Renew the lease. Returns ``(still_ours, cancel_requested)``."""
        now = time.time()
        with self._tx() as c:
            r = c.execute(
                jobs.update()
                .where(jobs.c.id == job_id, jobs.c.lease == lease, jobs.c.status == "running")
                .values(heartbeat_at=now)
            )
            if r.rowcount != 1:
                return False, False
            cancel = c.execute(sa.select(jobs.c.cancel_requested).where(jobs.c.id == job_id)).scalar_one()
        return True, bool(cancel)

    def set_progress(self, job_id: str, lease: str, stage: str, percent: float, message: str) -> bool:
        now = time.time()
        with self._tx() as c:
            r = c.execute(
                jobs.update()
                .where(jobs.c.id == job_id, jobs.c.lease == lease, jobs.c.status == "running")
                .values(stage=stage, percent=float(percent), message=message[:500], progress_at=now, updated_at=now)
            )
        return r.rowcount == 1

    def finish(
        self,
        job_id: str,
        lease: str,
        status: str,
        *,
        error: dict | None = None,
        artifacts: list | None = None,
        verdict: dict | None = None,
        message: str = "",
    ) -> bool:
        assert status in TERMINAL
        now = time.time()
        vals: dict[str, Any] = {
            "status": status,
            "finished_at": now,
            "updated_at": now,
            "lease": None,
            "stage": status,
            "message": message or status,
        }
        if status == "succeeded":
            vals["percent"] = 100.0
        if error is not None:
            vals["error"] = json.dumps(error)
        if artifacts is not None:
            vals["artifacts"] = json.dumps(artifacts)
        if verdict is not None:
            vals["verdict"] = json.dumps(verdict)
        with self._tx() as c:
            r = c.execute(
                jobs.update()
                .where(jobs.c.id == job_id, jobs.c.lease == lease, jobs.c.status == "running")
                .values(**vals)
            )
        return r.rowcount == 1

    def requeue(self, job_id: str, lease: str | None, message: str) -> str | None:
        """Put a running job back in the queue (its worker died or gave it up).

        A job whose cancel was requested is finished as ``canceled`` instead
        (no worker would claim it). Returns the new status, or None when the
        job was not running under ``lease``.
        """
        now = time.time()
        q = jobs.update().where(jobs.c.id == job_id, jobs.c.status == "running")
        if lease is not None:
            q = q.where(jobs.c.lease == lease)
        with self._tx() as c:
            r = c.execute(
                q.where(jobs.c.cancel_requested.is_(False)).values(
                    status="queued",
                    lease=None,
                    lease_worker=None,
                    stage="queued",
                    percent=0.0,
                    message=message,
                    enqueued_at=now,
                    updated_at=now,
                )
            )
            if r.rowcount == 1:
                return "queued"
            r = c.execute(
                q.where(jobs.c.cancel_requested.is_(True)).values(
                    status="canceled", lease=None, finished_at=now, updated_at=now, stage="canceled",
                    message="canceled (its worker stopped before it could stop the job)",
                )
            )
        return "canceled" if r.rowcount == 1 else None

    def fail_unleased(self, job_id: str, lease: str | None, error: dict) -> bool:
        now = time.time()
        q = jobs.update().where(jobs.c.id == job_id, jobs.c.status == "running")
        if lease is not None:
            q = q.where(jobs.c.lease == lease)
        with self._tx() as c:
            r = c.execute(
                q.values(
                    status="failed",
                    lease=None,
                    finished_at=now,
                    updated_at=now,
                    stage="failed",
                    message=error["detail"],
                    error=json.dumps(error),
                )
            )
        return r.rowcount == 1

    def stale_running(self, older_than: float) -> list[dict]:
        with self.engine.connect() as c:
            rows = (
                c.execute(jobs.select().where(jobs.c.status == "running", jobs.c.heartbeat_at < older_than))
                .mappings()
                .all()
            )
        return [dict(r) for r in rows]

    def queued_before(self, t: float) -> list[dict]:
        with self.engine.connect() as c:
            rows = (
                c.execute(
                    sa.select(jobs.c.id, jobs.c.enqueued_at).where(jobs.c.status == "queued", jobs.c.enqueued_at < t)
                )
                .mappings()
                .all()
            )
        return [dict(r) for r in rows]

    def touch_enqueued(self, job_id: str) -> None:
        with self._tx() as c:
            c.execute(
                jobs.update().where(jobs.c.id == job_id, jobs.c.status == "queued").values(enqueued_at=time.time())
            )

    def set_callback_status(self, job_id: str, status: str, at: float | None = None) -> None:
        """Write a job's ``callback_status`` (and ``callback_at``, the time of the last attempt, if given)."""
        vals: dict[str, Any] = {"callback_status": status}
        if at is not None:
            vals["callback_at"] = at
        with self._tx() as c:
            c.execute(jobs.update().where(jobs.c.id == job_id).values(**vals))

    def orphan_callbacks(self, older_than: float) -> list[str]:
        """Finished jobs whose callback is pending or retrying with no attempt since ``older_than``."""
        q = sa.select(jobs.c.id).where(
            jobs.c.status.in_(TERMINAL),
            jobs.c.callback_url.is_not(None),
            jobs.c.callback_status.in_(("pending", "retrying")),
            sa.or_(jobs.c.callback_at.is_(None), jobs.c.callback_at < older_than),
        )
        with self.engine.connect() as c:
            return [r[0] for r in c.execute(q).all()]

    def jobs_by_status(self) -> dict[str, int]:
        with self.engine.connect() as c:
            rows = c.execute(sa.select(jobs.c.status, sa.func.count()).group_by(jobs.c.status)).all()
        return {s: int(n) for s, n in rows}

    # --------------------------------------------------------- idempotency
    def idempotent_get(self, owner: str, key: str) -> dict | None:
        """The stored row of an idempotency key, or None."""
        with self.engine.connect() as c:
            r = (
                c.execute(
                    idempotency_rows.select().where(idempotency_rows.c.owner == owner, idempotency_rows.c.key == key)
                )
                .mappings()
                .first()
            )
        return dict(r) if r else None

    # ------------------------------------------------------------- workers
    def worker_beat(self, wid: str, host: str, pid: int, threads: int, started: float) -> None:
        now = time.time()
        with self._tx() as c:
            r = c.execute(workers.update().where(workers.c.id == wid).values(heartbeat_at=now))
            if r.rowcount == 0:
                c.execute(
                    workers.insert().values(
                        id=wid, host=host, pid=pid, threads=threads, started_at=started, heartbeat_at=now
                    )
                )

    def worker_gone(self, wid: str) -> None:
        with self._tx() as c:
            c.execute(workers.delete().where(workers.c.id == wid))

    def live_workers(self, since: float) -> list[dict]:
        with self.engine.connect() as c:
            return [
                dict(r) for r in c.execute(workers.select().where(workers.c.heartbeat_at >= since)).mappings().all()
            ]
