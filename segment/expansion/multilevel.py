"""Multilevel alpha-expansion (Sec. 5.2 on a cluster graph, then at full resolution).

A start comes from the fine greedy cover (restart 0) or from expansion on
clusters of about :data:`CLUSTER_SIZE` faces (:mod:`segment.coarse`); it is
refined by sweeps restricted to a band around the seams, where labels not in
use are offered only near the violated edges they may heal and the pieces
they may take over (local moves).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from segment.coarse import CoarseProblem, cluster_faces
from segment.constraints import seed_no_seam
from segment.energy import Energy, SegmentationProblem
from segment.expansion.options import ExpansionOptions, RunResult
from segment.expansion.run import run_expansion
from segment.expansion.start import greedy_labels

#: Faces per cluster of the coarse level at most.
CLUSTER_SIZE = 48
#: Width of the refinement band around seams, in face rings.
BAND_RINGS = 4
#: A label not in use moves locally only when its whole set within the band has
#: more faces than this (smaller moves are cheap anyway).
LOCAL_MIN = 20_000
#: Local moves that may only heal (no takeover) are tried in the first phase only.
LOCAL_HEAL: Literal["first", "all"] = "first"


@dataclass
class Start:
    """A multilevel restart's start labeling, before refinement."""

    labels: np.ndarray  # (m,) int64, no-seam regions seeded
    energy: Energy
    rng: np.random.Generator  # the restart's generator, continued by the refinement
    history: list
    sweeps: int
    accepted: int
    restart: int


def coarse_problem(problem: SegmentationProblem) -> CoarseProblem:
    """The cluster problem of the multilevel coarse level (:mod:`segment.coarse`),
    without the shell constraint (see :data:`CLUSTER_SIZE`): cluster boundaries
    zigzag, so their outward tangents fail Eq. 4 for almost any pair of
    directions, and a coarse level that counted those violations would settle
    for fewer labels with hundreds of them, which the refinement cannot undo.
    The refinement always uses the problem's own constraint."""
    base = problem.with_options(shell="none") if problem.options.shell != "none" else problem
    return CoarseProblem(base, cluster_faces(problem, CLUSTER_SIZE))


def multilevel_start(
    problem: SegmentationProblem,
    options: ExpansionOptions,
    rng: np.random.Generator,
    restart: int,
    progress: Callable[[float, str], None] | None = None,
    coarse=None,
) -> Start:
    """A multilevel restart's start: the fine greedy cover (restart 0) or
    expansion on the coarse cluster graph from a jittered greedy cover of
    the clusters (the others).

    The greedy cover finds the ideal decompositions of simple shapes (two
    hemispheres of a sphere) that clusters straddling their boundary cannot
    express; the coarse level explores globally at a fraction of the cost
    and, on large meshes, starts the refinement much closer to the optimum
    (CHANGELOG). The coarse energies are exact fine energies (see
    :mod:`segment.coarse`) of the coarse level's constraint (no shell, see
    :func:`coarse_problem`); when that is the problem's own, the history is
    monotone like a flat run's, otherwise it starts with the refinement.
    ``coarse`` is :func:`coarse_problem` (built here when None).
    """
    hist: list = []
    sweeps = accepted = 0
    if restart == 0:
        labels0 = greedy_labels(problem)
    else:
        if coarse is None:
            coarse = coarse_problem(problem)
        init_c = greedy_labels(coarse, rng, 0.3)
        rc = run_expansion(coarse, init_c, rng, options.max_sweeps, progress, restart, screen=options.screen,
                           heal_limit=options.coarse_heal_limit)
        labels0 = coarse.expand(rc.labels)
        # a relaxed coarse energy is not the problem's: only the refinement's history counts then
        hist = list(rc.history) if coarse.options.shell == problem.options.shell else []
        sweeps, accepted = rc.sweeps, rc.accepted
    labels0 = seed_no_seam(problem, labels0)
    return Start(labels0, problem.energy(labels0), rng, hist, sweeps, accepted, restart)


def multilevel_refine(
    problem: SegmentationProblem,
    options: ExpansionOptions,
    start: Start,
    progress: Callable[[float, str], None] | None = None,
) -> RunResult:
    """Refinement of a start: sweeps restricted to faces within
    :data:`BAND_RINGS` rings of a seam, with local moves for labels not in use
    (``options.local_rings``, :data:`LOCAL_MIN`, :data:`LOCAL_HEAL`)."""
    rf = run_expansion(problem, start.labels, start.rng, options.max_sweeps, progress, start.restart,
                       band_rings=BAND_RINGS, screen=options.screen, heal_limit=options.heals(problem),
                       local_rings=options.local_rings, local_min=LOCAL_MIN, local_heal=LOCAL_HEAL)
    hist = start.history + list(rf.history)
    sweeps, accepted = start.sweeps + rf.sweeps, start.accepted + rf.accepted
    return RunResult(rf.labels, rf.energy, hist, sweeps, accepted, start.restart)


def multilevel_run(
    problem: SegmentationProblem,
    options: ExpansionOptions,
    rng: np.random.Generator,
    restart: int,
    progress: Callable[[float, str], None] | None = None,
    labels0: np.ndarray | None = None,
    coarse=None,
) -> RunResult:
    """One multilevel restart: :func:`multilevel_start` (or ``labels0``, a
    previous labeling), then :func:`multilevel_refine`."""

    def sub(lo, hi):
        return None if progress is None else (lambda f, msg: progress(lo + (hi - lo) * f, msg))

    if labels0 is None:
        start = multilevel_start(problem, options, rng, restart, sub(0.0, 0.5), coarse)
    else:
        labels0 = seed_no_seam(problem, labels0)
        start = Start(labels0, problem.energy(labels0), rng, [], 0, 0, restart)
    return multilevel_refine(problem, options, start, sub(0.5, 1.0))
