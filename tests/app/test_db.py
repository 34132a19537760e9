"""Job records under concurrency (app.db): the active-jobs limit and idempotency keys
hold for requests in threads, on SQLite and on PostgreSQL; a dead worker's canceled job ends."""

import threading
import time

import pytest
import sqlalchemy as sa
from helpers.services import PrivatePostgres, have_postgres

from app.db import Store, TooManyActive, idempotency_rows, jobs


@pytest.fixture(params=["sqlite", "postgresql"])
def store(request, tmp_path):
    if request.param == "sqlite":
        st = Store(f"sqlite:///{tmp_path / 'jobs.db'}")
        st.create_schema()
        yield st
        return
    if not have_postgres():
        pytest.skip("needs PostgreSQL binaries (.ci/run installs them)")
    pg = PrivatePostgres()
    pg.start()
    try:
        st = Store(pg.url)
        st.create_schema()
        yield st
        st.engine.dispose()
    finally:
        pg.destroy()


def _in_threads(n: int, fn) -> list:
    """Call ``fn(i)`` in ``n`` threads released at once; results or exceptions, in order."""
    out: list = [None] * n
    gate = threading.Barrier(n)

    def run(i):
        gate.wait()
        try:
            out[i] = fn(i)
        except Exception as exc:  # noqa: BLE001 (collected for the assertions)
            out[i] = exc

    ts = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(60)
    return out


def _count(st: Store, table, **where) -> int:
    q = sa.select(sa.func.count()).select_from(table)
    for k, v in where.items():
        q = q.where(table.c[k] == v)
    with st.engine.connect() as c:
        return int(c.execute(q).scalar_one())


def test_active_job_limit_holds_under_concurrent_creation(store):
    out = _in_threads(12, lambda i: store.create_job("key_a", "mesh_1", {}, None, max_active=4))
    made = [r for r in out if not isinstance(r, Exception)]
    refused = [r for r in out if isinstance(r, TooManyActive)]
    assert len(made) == 4 and len(refused) == 8, out
    assert _count(store, jobs, owner="key_a") == 4
    # another key has its own quota
    assert store.create_job("key_b", "mesh_1", {}, None, max_active=4).created


def test_idempotency_key_creates_one_job_under_concurrency(store):
    def create(i):
        return store.create_job("key_a", "mesh_1", {}, None, max_active=100, idempotency=("walk-1", "h" * 64),
                                render=lambda job: {"id": job["id"]})

    out = _in_threads(6, create)
    assert not any(isinstance(r, Exception) for r in out), out
    assert sum(r.created for r in out) == 1
    ids = {r.job["id"] for r in out}
    assert len(ids) == 1 and _count(store, jobs, owner="key_a") == 1
    assert _count(store, idempotency_rows, owner="key_a") == 1
    (job_id,) = ids
    assert all(r.replay["response"] == f'{{"id": "{job_id}"}}' for r in out if not r.created)


def test_reaper_finishes_a_dead_workers_canceled_job(store):
    job = store.create_job("key_a", "mesh_1", {}, "https://93.184.216.34/hook").job
    claim = store.claim(job["id"], "w1")
    assert claim is not None
    store.request_cancel("key_a", job["id"])  # flagged for a worker that then dies
    assert store.requeue(job["id"], claim.lease, "worker died") == "canceled"
    after = store.get_job(None, job["id"])
    assert after["status"] == "canceled" and after["finished_at"] is not None
    assert store.claim(job["id"], "w2") is None
    # without a cancel the same call re-queues
    other = store.create_job("key_a", "mesh_1", {}, None).job
    c2 = store.claim(other["id"], "w1")
    assert store.requeue(other["id"], c2.lease, "worker died") == "queued"


def test_a_job_canceled_while_queued_leaves_its_callback_to_the_reaper(store):
    job = store.create_job("key_a", "mesh_1", {}, "https://93.184.216.34/hook").job
    store.request_cancel("key_a", job["id"])
    assert store.get_job(None, job["id"])["callback_status"] == "pending"
    assert store.orphan_callbacks(time.time()) == [job["id"]]
    store.set_callback_status(job["id"], "pending", at=time.time())
    assert store.orphan_callbacks(time.time() - 60) == []  # attempted just now: not an orphan
