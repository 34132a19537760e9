"""Restarts of the optimizer (flat or multilevel) on worker processes; the best wins."""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, wait
from dataclasses import replace

import numpy as np

from segment.constraints import seed_no_seam
from segment.energy import SegmentationProblem
from segment.expansion.multilevel import Start, coarse_problem, multilevel_refine, multilevel_start
from segment.expansion.options import ExpansionOptions, ExpansionResult, RunResult
from segment.expansion.run import run_expansion
from segment.expansion.start import greedy_labels

_SHARED_PROGRESS = None  # per-restart fractions, shared with forked workers
_WORKER_DATA = None  # (problem, coarse problem or None), inherited by forked workers


def _init_worker(shared, problem, coarse, labels0) -> None:
    global _SHARED_PROGRESS, _WORKER_DATA
    _SHARED_PROGRESS = shared
    _WORKER_DATA = (problem, coarse, labels0)


def pool_size(jobs: int, workers: int) -> int:
    """Processes for ``jobs`` restarts of about equal length on ``workers``
    cores: ``workers``, or more when the jobs side by side finish sooner than
    queued (three on two cores: 1.5 rounds of work instead of two), at most
    twice ``workers``; ties take fewer processes (each holds its own state)."""
    if workers <= 1:
        return 1

    def makespan(p: int) -> tuple[float, int]:
        return math.ceil(jobs / p) * max(1.0, p / workers), p

    return min(range(workers, max(workers, min(jobs, 2 * workers)) + 1), key=makespan)


def restart_processes(restarts: int, workers: int) -> int:
    """The most worker processes :func:`minimize` runs for ``restarts`` restarts
    (multilevel: restart 0's greedy cover is quick and does not count)."""
    return max(pool_size(restarts, workers), pool_size(restarts - 1, workers))


def _flat_restart(problem, options, r, progress=None, labels0=None) -> RunResult:
    rng = np.random.default_rng([options.seed, r])
    init = labels0 if labels0 is not None else greedy_labels(problem, rng if r > 0 else None, 0.3 if r > 0 else 0.0)
    init = seed_no_seam(problem, init)
    return run_expansion(problem, init, rng, options.max_sweeps, progress, restart=r, screen=options.screen,
                         heal_limit=options.heals(problem))


def _job_span(job) -> tuple[int, float, float]:
    """(restart, lo, hi): the part of its restart's progress a job covers."""
    kind, arg, _ = job
    if kind == "refine":
        return arg.restart, 0.5, 1.0
    return arg, 0.0, 0.5 if kind == "start" else 1.0


def _run_job(job, problem, coarse, labels0, prog):
    """One job: ("flat", r, options), from ``labels0`` when given, ("start", r,
    options) or ("refine", start, options)."""
    kind, arg, options = job
    if kind == "flat":
        return _flat_restart(problem, options, arg, prog, labels0)
    if kind == "start":
        return multilevel_start(problem, options, np.random.default_rng([options.seed, arg]), arg, prog, coarse)
    return multilevel_refine(problem, options, arg, prog)


def _job(job):
    """:func:`_run_job` in a worker, on the inherited problem, progress to the shared array."""
    r, lo, hi = _job_span(job)

    def prog(f, msg):
        if _SHARED_PROGRESS is not None:
            _SHARED_PROGRESS[r] = lo + (hi - lo) * f

    res = _run_job(job, *_WORKER_DATA, prog)
    prog(1.0, "")
    return res


def minimize(
    problem: SegmentationProblem,
    options: ExpansionOptions = ExpansionOptions(),
    progress: Callable[[str, float, str], None] | None = None,
    labels0: np.ndarray | None = None,
) -> ExpansionResult:
    """Alpha-expansion with restarts; returns the lowest-energy run.

    Flat: every restart is a full run. Multilevel: every restart builds a
    start (:func:`multilevel_start`); the ``options.refine`` starts of
    lowest exact energy are refined (:func:`multilevel_refine`), the others
    are returned as they are (``refined=False``). With ``labels0``, only
    ``options.refine`` restarts run (either strategy), each refining it with
    its own label orders. Restarts run in ``options.workers`` processes, or
    a few more when that finishes the first phase sooner (:func:`pool_size`)
    (forked: the problem is inherited, not copied); the result does not
    depend on their number.

    Parameters
    ----------
    problem : SegmentationProblem
    options : ExpansionOptions
    progress : callable, optional
        ``progress(stage, fraction, message)``; restarts report as they finish
        (in-process runs also report within their sweeps).
    labels0 : (m,) int64, optional
        Start every restart from this labeling (e.g. a previous job's).
    """
    R = options.restarts
    multilevel = options.resolve(problem) == "multilevel"
    given = None
    if labels0 is not None:  # every restart refines the same start, as many as a cold run refines
        R = max(1, min(R, options.refine or R))
        options = replace(options, restarts=R)
        if multilevel:
            init = seed_no_seam(problem, labels0)
            e0 = problem.energy(init)
            given = [Start(init, e0, np.random.default_rng([options.seed, r]), [], 0, 0, r) for r in range(R)]
    timings: dict = {}
    t0 = time.perf_counter()
    coarse = coarse_problem(problem) if multilevel and R > 1 and given is None else None
    if coarse is not None:
        timings["coarse"] = time.perf_counter() - t0
    frac = np.zeros(R)

    def report(msg):
        if progress is not None:
            progress("segment", float(np.mean(frac)), msg)

    if options.workers <= 1 or R == 1:

        def run_jobs(jobs, what):
            out = []
            for t, job in enumerate(jobs):
                r, lo, hi = _job_span(job)

                def prog(f, msg, r=r, lo=lo, hi=hi, t=t):
                    frac[r] = lo + (hi - lo) * f
                    report(f"{what} {t + 1}/{len(jobs)}: {msg}")

                out.append(_run_job(job, problem, coarse, labels0, prog))
                prog(1.0, "done")
            return out

        runs = _staged(options, multilevel, run_jobs, frac, timings, given=given)
    else:
        ctx = mp.get_context("fork" if os.name == "posix" else "spawn")
        shared = ctx.Array("d", R, lock=False)
        # the first phase's jobs: flat runs, coarse starts (restart 0 is quick) or given starts' refinements
        jobs = R - 1 if multilevel and given is None else R
        with ProcessPoolExecutor(max_workers=pool_size(jobs, options.workers), mp_context=ctx,
                                 initializer=_init_worker,
                                 initargs=(shared, problem, coarse, labels0)) as ex:

            def run_jobs(jobs, what):
                futs = [ex.submit(_job, job) for job in jobs]
                pending = set(futs)
                while pending:
                    _done, pending = wait(pending, timeout=0.5)
                    frac[:] = shared[:]
                    report(f"{what}: {len(jobs) - len(pending)}/{len(jobs)} done")
                return [f.result() for f in futs]

            def sync(f):
                shared[:] = f

            runs = _staged(options, multilevel, run_jobs, frac, timings, sync, given)
    best = min(runs, key=lambda x: (x.energy.key(), x.restart))
    return ExpansionResult(best=best, runs=runs, timings_s=timings)


def _staged(options, multilevel, run_jobs, frac, timings, sync=None, given=None) -> list:
    """The restarts' jobs: flat runs, or multilevel starts (``given``: starts
    already made, one per restart), then the refinement of the
    ``options.refine`` best starts; phase times go to ``timings``."""
    R = options.restarts
    t = time.perf_counter()
    if not multilevel:
        runs = run_jobs([("flat", r, options) for r in range(R)], "restarts")
        timings["restarts"] = time.perf_counter() - t
        return runs
    if given is None:  # the coarse starts first: restart 0's greedy cover is quick and fills a worker's tail
        jobs = [("start", r, options) for r in [*range(1, R), 0]]
        starts = sorted(run_jobs(jobs, "starts"), key=lambda s: s.restart)
    else:
        starts = given
    timings["starts"] = time.perf_counter() - t
    t = time.perf_counter()
    order = sorted(range(R), key=lambda r: (starts[r].energy.key(), r))
    chosen = set(order if options.refine is None else order[: options.refine])
    for r in range(R):
        if r not in chosen:
            frac[r] = 1.0
    if sync is not None:
        sync(frac)
    refined = run_jobs([("refine", starts[r], options) for r in sorted(chosen)], "refinements")
    timings["refine"] = time.perf_counter() - t
    by_r = {x.restart: x for x in refined}
    return [by_r[r] if r in chosen else
            RunResult(s.labels, s.energy, list(s.history), s.sweeps, s.accepted, r, refined=False)
            for r, s in enumerate(starts)]
