"""Makes the upload parser's forkserver die with the API process.

:mod:`app.parsing` preloads this module into its forkserver; there it asks the
kernel for SIGKILL when the parent (the API process) dies, so a killed server
leaves no parser processes behind. Imported anywhere else it does nothing.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """SIGKILL this process when its parent dies (Linux; a no-op elsewhere)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the parent died before the request
        os._exit(0)


if sys.argv == ["-c"] and "multiprocessing.forkserver" in sys.modules:  # in the forkserver only
    die_with_parent()
