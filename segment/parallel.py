"""Work spread over forked processes that inherit its inputs.

The deformation's segments and the export are numpy and numba work on
large arrays that mostly holds the GIL; forked processes run it side by side and
inherit the arrays instead of pickling them (only the results
come back). Elsewhere than on POSIX the work runs in this process. (The
segmentation's restarts keep their own pool, :mod:`segment.expansion.driver`.)

Forked work must not use a library's thread pool that this process may
have used: numba's OpenMP threads (a forked child that starts a parallel
region is terminated; kernels that have both pick the serial one where
:func:`in_worker`) and manifold3d's (a forked child hangs), so mold
booleans stay in this process.
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import os
import types
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

_TASKS: dict[int, Callable[[int], Any]] = {}  # inherited by the forked workers
_KEYS = itertools.count()
_IN_WORKER = False


def in_worker() -> bool:
    """Whether this code runs in a forked worker of this module (its kernels
    must then be numba's serial ones, see the module docstring)."""
    return _IN_WORKER


def serial_twin(kernel: Any) -> Any:
    """The serial numba twin of a ``parallel=True`` kernel: the same code (``prange``
    runs as ``range``), compiled and cached under its own name (numba's cache
    names a kernel by its function, and the twin would load the parallel code)."""
    import numba as nb

    f = kernel.py_func
    twin = types.FunctionType(f.__code__, f.__globals__, f"{f.__name__}_serial", f.__defaults__, f.__closure__)
    twin.__qualname__ = f"{f.__qualname__}_serial"
    return nb.njit(cache=True)(twin)


def _run(key: int, i: int) -> Any:
    global _IN_WORKER
    _IN_WORKER = True
    return _TASKS[key](i)


def _forks() -> bool:
    return os.name == "posix"


def fork_imap(fn: Callable[[Any], Any], items: Sequence[Any], workers: int) -> Iterator[Any]:
    """``fn(x)`` for each of ``items`` on up to ``workers`` forked processes,
    yielded in order as they are done (items are started in order).

    ``fn`` may be a closure: the workers inherit it. Its results must pickle.
    """
    n = min(workers, len(items))
    if n <= 1 or not _forks():
        yield from (fn(x) for x in items)
        return
    key = next(_KEYS)
    _TASKS[key] = lambda i: fn(items[i])
    try:
        with ProcessPoolExecutor(n, mp_context=mp.get_context("fork")) as ex:
            yield from ex.map(_run, [key] * len(items), range(len(items)))
    finally:
        _TASKS.pop(key, None)


def fork_map(fn: Callable[[Any], Any], items: Sequence[Any], workers: int) -> list:
    """``[fn(x) for x in items]`` on up to ``workers`` forked processes (:func:`fork_imap`)."""
    return list(fork_imap(fn, items, workers))


def fork_submit(fn: Callable[..., Any], *args: Any, fork: bool = True) -> Future:
    """``fn(*args)`` started in a forked process; the future holds its result
    (or its exception). With ``fork`` False, or off POSIX, it runs here and
    the future is done on return."""
    if not fork or not _forks():
        done: Future = Future()
        try:
            done.set_result(fn(*args))
        except Exception as exc:
            done.set_exception(exc)
        return done
    key = next(_KEYS)
    _TASKS[key] = lambda _i: fn(*args)
    ex = ProcessPoolExecutor(1, mp_context=mp.get_context("fork"))
    try:
        fut = ex.submit(_run, key, 0)  # with fork, the worker starts here and holds the task
    finally:
        del _TASKS[key]
    ex.shutdown(wait=False)  # the worker finishes the task, then exits
    return fut
