"""Callback deliveries, apart from the job threads.

A job's completion call is posted by a small pool of delivery threads of its
own (``callback_threads``), never by the thread that runs jobs: an endpoint
that hangs or refuses delays only other callbacks, and the next job starts at
once. Failed attempts are retried after 1, 2, 4, ... seconds by one scheduler
thread (no thread sleeps through a backoff). The job record's
``callback_status`` is ``pending`` or ``retrying`` while a delivery is under
way and ``delivered`` or ``failed`` at the end; ``callback_at`` marks the last
attempt, so the reaper (:meth:`app.worker.Runtime.reap_once`) re-delivers
callbacks that a dead process left pending. Delivery is at least once; receivers deduplicate
by the ``webhook-id`` header.
"""

from __future__ import annotations

import heapq
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

log = logging.getLogger("heightcut.delivery")

#: Seconds before retry 1, 2, ...; the delivery fails after the last.
RETRY_DELAYS_S = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0)
#: A pending delivery whose last attempt is older than this was left by a dead process.
ORPHAN_AFTER_S = 120.0

#: ``attempt(job_id) -> "delivered" | "failed" | "retry"``: one delivery attempt.
Attempt = Callable[[str], str]


class Deliveries:
    """A bounded pool of delivery threads and a retry scheduler.

    Parameters
    ----------
    attempt : callable
        One attempt for a job: returns ``"delivered"``, ``"failed"`` (give up,
        e.g. a refused URL) or ``"retry"``.
    set_status : callable
        ``set_status(job_id, status)`` writes the job's ``callback_status``.
    threads : int
        Delivery threads.
    delays : sequence of float
        Seconds before each retry.
    """

    def __init__(self, attempt: Attempt, set_status: Callable[[str, str], None], threads: int = 4,
                 delays: tuple[float, ...] = RETRY_DELAYS_S):
        self.attempt, self.set_status, self.delays = attempt, set_status, delays
        self.pool = ThreadPoolExecutor(threads, thread_name_prefix="heightcut-callback")
        self._due: list[tuple[float, str, int]] = []
        self._busy: set[str] = set()
        self._cv = threading.Condition()
        self._closed = False
        threading.Thread(target=self._schedule, daemon=True, name="heightcut-callback-retry").start()

    def submit(self, job_id: str) -> None:
        """Deliver ``job_id``'s callback soon (ignored while one is under way in this process)."""
        with self._cv:
            if job_id in self._busy or self._closed:
                return
            self._busy.add(job_id)
        self.pool.submit(self._run, job_id, 0)

    def in_flight(self) -> set[str]:
        """Jobs whose delivery this process is doing or will retry."""
        with self._cv:
            return set(self._busy)

    def _run(self, job_id: str, tries: int) -> None:
        try:
            outcome = self.attempt(job_id)
        except Exception as exc:  # a bug or a database outage: retry like a failed post
            log.warning("callback of %s: %s", job_id, exc)
            outcome = "retry"
        if outcome == "retry" and tries < len(self.delays):
            self._safe_status(job_id, "retrying")
            with self._cv:
                heapq.heappush(self._due, (time.monotonic() + self.delays[tries], job_id, tries + 1))
                self._cv.notify()
            return
        self._safe_status(job_id, "delivered" if outcome == "delivered" else "failed")
        with self._cv:
            self._busy.discard(job_id)

    def _safe_status(self, job_id: str, status: str) -> None:
        try:
            self.set_status(job_id, status)
        except Exception as exc:  # the status is informative; the delivery goes on
            log.warning("callback status of %s not written: %s", job_id, exc)

    def _schedule(self) -> None:
        while True:
            with self._cv:
                while not self._closed and (not self._due or self._due[0][0] > time.monotonic()):
                    self._cv.wait(None if not self._due else max(0.0, self._due[0][0] - time.monotonic()))
                if self._closed:
                    return
                _, job_id, tries = heapq.heappop(self._due)
            self.pool.submit(self._run, job_id, tries)

    def close(self) -> None:
        """Stop scheduling retries and wait for running attempts (pending ones are recovered later)."""
        with self._cv:
            self._closed = True
            self._cv.notify()
        self.pool.shutdown(wait=True, cancel_futures=True)
