"""A hard memory limit on a job's process (and every process it starts).

The limit is the soft ``RLIMIT_AS`` (address space), inherited by the
expansion's worker processes, so a job that outgrows its budget gets a
``MemoryError`` in its own process instead of the kernel's OOM killer taking
the machine's other jobs with it. The hard limit is left as it was, so the
handler can lift the soft one again to write its error.
"""

from __future__ import annotations

import resource


def apply_limit(limit_bytes: int) -> None:
    """Limit this process's address space to ``limit_bytes`` (0: no limit)."""
    if limit_bytes <= 0:
        return
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = limit_bytes if hard == resource.RLIM_INFINITY else min(limit_bytes, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))


def lift_limit() -> None:
    """Raise the soft limit back to the hard one (to report the failure)."""
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (hard, hard))


def describe(limit_bytes: int) -> str:
    """``limit_bytes`` for a message: ``3.5 GiB``."""
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20)):
        if limit_bytes >= size:
            return f"{limit_bytes / size:.3g} {unit}"
    return f"{limit_bytes} bytes"
