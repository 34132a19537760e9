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


def test_a_serial_twin_runs_in_a_worker_after_the_parallel_kernel_ran_here():
    """The parallel kernel would terminate a forked worker (numba's OpenMP threads
    are not fork-safe); its serial twin gives the same numbers there."""
    import numba

    from segment.parallel import in_worker, serial_twin

    @numba.njit(parallel=True)
    def squares(x):
        out = np.empty_like(x)
        for i in numba.prange(len(x)):
            out[i] = x[i] * x[i]
        return out

    twin = serial_twin(squares)
    x = np.linspace(0.0, 1.0, 1001)
    want = squares(x)
    assert not in_worker()
    got = fork_map(lambda k: (in_worker(), twin(x * k)), [1, 2], 2)
    assert got[0][0] and got[1][0]
    np.testing.assert_array_equal(got[0][1], want)
    np.testing.assert_array_equal(got[1][1], squares(2 * x))
