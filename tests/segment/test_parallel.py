"""Forked workers (segment.parallel): same results, in order, as a loop."""

import numpy as np
import pytest

from segment.parallel import fork_map


def test_fork_map_returns_what_a_loop_returns_in_order():
    big = np.arange(1_000_000, dtype=np.float64)  # inherited by the workers, never pickled

    def work(k: int) -> float:
        return float(big[k::7].sum())

    items = list(range(7))
    assert fork_map(work, items, 2) == [work(k) for k in items]
    assert fork_map(work, items, 1) == [work(k) for k in items]
    assert fork_map(work, [], 2) == []


def test_fork_map_passes_a_worker_error_on():
    def fail(k: int) -> int:
        raise ValueError(f"item {k}")

    with pytest.raises(ValueError, match="item"):
        fork_map(fail, [1, 2], 2)


def test_fork_submit_runs_beside_the_caller_and_returns_or_raises():
    import os

    from segment.parallel import fork_submit

    big = np.ones(1_000_000)
    fut = fork_submit(lambda a, b: (float(big.sum()) + a + b, os.getpid()), 1.0, 2.0)
    assert fut.result(timeout=60)[0] == 1_000_003.0 and fut.result()[1] != os.getpid()
    here = fork_submit(lambda: os.getpid(), fork=False)
    assert here.done() and here.result() == os.getpid()

    def fail() -> None:
        raise OSError("disk full")

    for fork in (True, False):
        with pytest.raises(OSError, match="disk full"):
            fork_submit(fail, fork=fork).result(timeout=60)


def test_fork_map_works_after_numba_used_its_threads_here():
    """Once this process has run a numba parallel kernel (its OpenMP threads), forked
    workers still run numpy work (the mold's width trials, the export)."""
    import numba

    @numba.njit(parallel=True)
    def total(x):
        s = 0.0
        for i in numba.prange(len(x)):
            s += x[i]
        return s

    assert total(np.ones(10_000)) == 10_000.0
    assert fork_map(lambda k: float(np.arange(k).sum()), [10, 20, 30], 2) == [45.0, 190.0, 435.0]
