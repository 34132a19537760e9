"""The hard memory limit of a job: its whole process tree, watched.

A job's restart workers are forked from it and share its pages, so neither
one process's resident set nor the sum of their resident sets is what the
job holds. The limit is checked on the sum of the tree's proportional set
sizes (PSS: each shared page split among its sharers), read from
``/proc/PID/smaps_rollup``, by :class:`MemoryWatch` (the service's
supervisor, the CLI). A tree over its limit is killed, so that a wrong
estimate (:mod:`pipeline.memory`) fails that job and leaves the machine and
its other jobs alone.

The address-space limit (``RLIMIT_AS``) is not used: it bounds one
process's mappings, not the memory of the tree (each forked worker would get
the whole limit again); address space runs far ahead of resident memory in
small jobs (numba, shared libraries, thread stacks: 0.9 GB mapped for 0.2 GB
held); and C++ extensions (manifold3d, PyMaxflow) abort on ``bad_alloc``
instead of raising ``MemoryError``.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable

from pipeline.memory import describe

__all__ = ["MemoryWatch", "describe", "kill_tree", "tree_pids", "tree_pss"]

def tree_pids(pid: int) -> list[int]:
    """``pid`` and all its descendants (gone ones are skipped)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            for t in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{t}/children") as fh:
                    todo += [int(c) for c in fh.read().split()]
        except (OSError, ValueError):
            continue
    return out


def tree_pss(pid: int) -> int:
    """Bytes the process tree of ``pid`` holds: the sum of its processes' PSS."""
    total = 0
    for p in tree_pids(pid):
        try:
            with open(f"/proc/{p}/smaps_rollup") as fh:
                for line in fh:
                    if line.startswith("Pss:"):
                        total += int(line.split()[1]) * 1024
                        break
        except (OSError, ValueError):
            continue
    return total


class MemoryWatch:
    """Samples a process tree's PSS every ``interval_s`` and calls ``on_exceed(pss)``
    once when it passes ``limit_bytes``.

    Parameters
    ----------
    pid : int
        Root of the tree (the job's process).
    limit_bytes : int
    on_exceed : callable
        ``on_exceed(pss_bytes)``, called from the watch's thread.
    interval_s : float
        Sampling period (reading a 3 GB process's ``smaps_rollup`` takes about 20 ms).
    """

    def __init__(self, pid: int, limit_bytes: int, on_exceed: Callable[[int], None], interval_s: float = 0.5):
        self.pid, self.limit, self.on_exceed, self.interval = pid, limit_bytes, on_exceed, interval_s
        self.peak = 0
        self.exceeded = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="memory-watch")

    def start(self) -> MemoryWatch:
        if self.limit > 0:
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join()

    def check(self) -> bool:
        """Sample once; True (and ``on_exceed`` called) when over the limit."""
        pss = tree_pss(self.pid)
        self.peak = max(self.peak, pss)
        if pss > self.limit and not self.exceeded:
            self.exceeded = True
            self.on_exceed(pss)
        return self.exceeded

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            if self.check():
                return


def kill_tree(pid: int, include_root: bool = True) -> None:
    """SIGKILL the descendants of ``pid`` (and ``pid`` itself)."""
    for p in reversed(tree_pids(pid)):
        if p == pid and not include_root:
            continue
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
