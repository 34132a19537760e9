"""Alpha-expansion with label costs (Herholz et al. 2015, Sec. 5.2).

Boykov-Veksler-Zabih 2001 expansion moves with the label-cost construction of
Delong-Osokin-Isack-Boykov 2012, on PyMaxflow.

One move for label alpha is a binary problem over the faces that may take
alpha (alpha's face set) and do not have it yet; x_p = 1 means "switch to
alpha". Every other face is fixed and its edges to movers become unary terms.
For an edge (p, q) with current labels a, b:

    E00 = V(a, b), E01 = V(a, alpha), E10 = V(alpha, b), E11 = 0.

It is submodular iff E00 <= E01 + E10, which always holds when E00 is finite
(a != b and neither equals alpha gives E01 + E10 >= 2|e|). Where the current
labeling already pays a hard term (E00 = big) the term is truncated by
raising the smaller of E01, E10 until E00 = E01 + E10, so the move stays a
valid cut and still rewards fixing the violated edge. A label L != alpha whose
faces are all movers gets an auxiliary node z_L that pays lambda while z_L
stays on the source side, with infinite edges p -> z_L from each face of L:
if any such face keeps L, z_L must stay and lambda is paid. Alpha's own cost
when alpha is new is not representable in the cut; the move is computed
without it and accepted only if the exact energy (counting it) decreases.

Every candidate move is checked against the exact energy, compared
lexicographically as (hard violations, finite energy); a move that would
raise it is rejected, so the energy never rises between accepted moves.

A start with violated hard terms (a greedy cover rarely is feasible) is
first improved in warm-up phases where the hard terms cost a finite amount
that grows tenfold per phase (notes: "run the first sweep with the hard
terms softened and raise them afterwards"); the exact, monotone phase
follows. The history records the exact energy after each warm-up phase and
after every accepted exact move.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, wait
from dataclasses import dataclass, field
import multiprocessing as mp
from typing import Callable

import maxflow
import numpy as np

from segment.energy import Energy, SegmentationProblem


@dataclass(frozen=True)
class ExpansionOptions:
    """Options of the optimizer.

    Attributes
    ----------
    restarts : int
        Independent runs with random label orders; the lowest energy wins
        (Sec. 5.2; default 4).
    max_sweeps : int
        Sweeps over all labels per run at most (default 8); a run stops
        earlier when a sweep accepts no move.
    workers : int
        Processes for restarts (default 2).
    seed : int
        Base seed; restart r uses ``default_rng([seed, r])``.
    """

    restarts: int = 4
    max_sweeps: int = 8
    workers: int = 2
    seed: int = 0


@dataclass
class RunResult:
    """One restart.

    Attributes
    ----------
    labels : (m,) int64
    energy : Energy
    history : list of tuple(int, float)
        Energy key (hard violations, finite energy) after the initial
        labeling and after every accepted move.
    sweeps : int
    accepted : int
    """

    labels: np.ndarray
    energy: Energy
    history: list = field(default_factory=list)
    sweeps: int = 0
    accepted: int = 0
    restart: int = 0


@dataclass
class ExpansionResult:
    """Best of all restarts plus each restart's final energy."""

    best: RunResult
    runs: list


def _gather(indptr: np.ndarray, data: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Concatenate CSR rows ``data[indptr[r]:indptr[r+1]]`` for r in rows."""
    starts, ends = indptr[rows], indptr[rows + 1]
    lens = ends - starts
    if lens.sum() == 0:
        return np.zeros(0, dtype=data.dtype)
    offs = np.repeat(starts - np.cumsum(np.r_[0, lens[:-1]]), lens)
    return data[np.arange(lens.sum()) + offs]


def greedy_labels(problem: SegmentationProblem, rng: np.random.Generator | None = None, jitter: float = 0.0) -> np.ndarray:
    """Initial labeling by greedy set cover.

    Repeatedly takes the face set that covers the most still-uncovered area
    where its faces are unmarked, and gives it the uncovered faces it
    contains. Marked faces count a tenth. A sphere so starts from two
    opposite hemispheres and a cube from two opposite corners, which plain
    expansion from a scattered start cannot always reach.

    Parameters
    ----------
    problem : SegmentationProblem
    rng : numpy.random.Generator, optional
        With ``jitter > 0``, each step's scores are multiplied by random
        factors in [1 - jitter, 1 + jitter] to diversify restarts.
    jitter : float

    Returns
    -------
    (m,) int64
    """
    import scipy.sparse as sp

    fsets = problem.facesets
    A = problem.face_area
    cols = np.repeat(np.arange(problem.L), np.diff(fsets.members_indptr))
    w = np.where(fsets.marked, 0.1, 1.0)
    inc = sp.csc_matrix((w, (fsets.members, cols)), shape=(problem.m, problem.L))
    member = sp.csc_matrix((np.ones_like(w), (fsets.members, cols)), shape=(problem.m, problem.L))
    labels = np.full(problem.m, -1, dtype=np.int64)
    remaining = np.ones(problem.m, dtype=bool)
    while remaining.any():
        score = inc.T @ (A * remaining)
        if rng is not None and jitter > 0:
            score = score * rng.uniform(1 - jitter, 1 + jitter, size=len(score))
        best = int(np.argmax(score))
        if score[best] <= 0:
            # zero-area leftovers: any set containing them
            best = int(np.argmax(member.T @ remaining.astype(float)))
        faces = fsets.faces_of(best)
        take = faces[remaining[faces]]
        labels[take] = best
        remaining[take] = False
    return labels


class _State:
    """Labeling with per-label counts for O(move) energy deltas."""

    def __init__(self, problem: SegmentationProblem, labels: np.ndarray):
        self.p = problem
        self.labels = labels.copy()
        self.count = np.bincount(labels, minlength=problem.L)
        en = problem.energy(self.labels)
        self.hard = en.hard_violations
        self.seam = en.seam

    def key(self) -> tuple[int, float]:
        return (self.hard, self.seam + self.p.options.label_cost * int((self.count > 0).sum()))

    def energy(self) -> Energy:
        return Energy(self.seam, self.p.options.label_cost * int((self.count > 0).sum()), self.hard)

    def edge_cost(self, e: np.ndarray, labels: np.ndarray) -> tuple[int, float]:
        a, b = labels[self.p.ei[e]], labels[self.p.ej[e]]
        s = a != b
        hard = self.p.pairwise_hard(e[s], a[s], b[s])
        return int(hard.sum()), float(self.p.length[e[s]][~hard].sum())


def expansion_move(state: _State, alpha: int, soft: float | None = None) -> bool:
    """Try one alpha-expansion; apply it if it lowers the exact energy.

    With ``soft`` set, hard terms cost ``soft`` each instead of infinity
    (the warm-up phases) and acceptance compares that softened energy.

    Returns
    -------
    bool
        True if the move was accepted (the labeling changed).
    """
    p = state.p
    labels = state.labels
    fa = p.facesets.faces_of(alpha)
    movers = fa[labels[fa] != alpha]
    if len(movers) == 0:
        return False
    k = len(movers)
    node = np.full(p.m, -1, dtype=np.int64)
    node[movers] = np.arange(k)
    e = np.unique(_gather(p.fe_indptr, p.fe, movers))
    i, j = p.ei[e], p.ej[e]
    ni, nj = node[i], node[j]
    a, b = labels[i], labels[j]
    al = np.full(len(e), alpha, dtype=np.int64)
    u0 = np.zeros(k)
    u1 = np.zeros(k)
    both = (ni >= 0) & (nj >= 0)
    oi = (ni >= 0) & (nj < 0)
    oj = (ni < 0) & (nj >= 0)
    # edges with one mover: unary terms
    if oi.any():
        eb = e[oi]
        np.add.at(u0, ni[oi], p.pairwise(eb, a[oi], b[oi], soft))
        np.add.at(u1, ni[oi], p.pairwise(eb, al[oi], b[oi], soft))
    if oj.any():
        eb = e[oj]
        np.add.at(u0, nj[oj], p.pairwise(eb, a[oj], b[oj], soft))
        np.add.at(u1, nj[oj], p.pairwise(eb, a[oj], al[oj], soft))
    g = maxflow.Graph[float](k + 16, int(both.sum()) + k)
    g.add_nodes(k)
    if both.any():
        eb = e[both]
        E00 = p.pairwise(eb, a[both], b[both], soft)
        E01 = p.pairwise(eb, a[both], al[both], soft)
        E10 = p.pairwise(eb, al[both], b[both], soft)
        # Truncation of non-submodular terms (E00 > E01 + E10, only where the
        # current labeling already pays a hard term): raise the smaller of
        # E01, E10 so that fixing the violated edge keeps its full incentive.
        excess = np.maximum(E00 - E01 - E10, 0.0)
        raise01 = E01 <= E10
        E01 = E01 + np.where(raise01, excess, 0.0)
        E10 = E10 + np.where(raise01, 0.0, excess)
        np.add.at(u1, ni[both], E10 - E00)
        np.add.at(u1, nj[both], -E10)
        C = E01 + E10 - E00
        g.add_edges(ni[both], nj[both], C, np.zeros_like(C))
    # label costs of labels that may vanish
    lam = p.options.label_cost
    if lam > 0:
        mlab = labels[movers]
        mcount = np.bincount(mlab, minlength=p.L)
        vanish = np.flatnonzero((mcount == state.count) & (state.count > 0))
        vanish = vanish[vanish != alpha]
        if len(vanish):
            z = g.add_nodes(len(vanish))
            zi = np.full(p.L, -1, dtype=np.int64)
            zi[vanish] = z
            g.add_grid_tedges(np.asarray(z), np.zeros(len(vanish)), np.full(len(vanish), lam))
            src = np.flatnonzero(zi[mlab] >= 0)
            g.add_edges(src, zi[mlab[src]], np.full(len(src), p.big), np.zeros(len(src)))
    lo = np.minimum(u0, u1)
    g.add_grid_tedges(np.arange(k), u1 - lo, u0 - lo)
    g.maxflow()
    switch = g.get_grid_segments(np.arange(k))
    if not switch.any():
        return False
    changed = movers[switch]
    # exact energy delta on the affected edges
    ec = np.unique(_gather(p.fe_indptr, p.fe, changed))
    h0, s0 = state.edge_cost(ec, labels)
    new = labels.copy()
    new[changed] = alpha
    h1, s1 = state.edge_cost(ec, new)
    count1 = state.count.copy()
    np.subtract.at(count1, labels[changed], 1)
    count1[alpha] += len(changed)
    old_key = state.key()
    new_key = (state.hard - h0 + h1, state.seam - s0 + s1 + lam * int((count1 > 0).sum()))
    if soft is not None:
        old_e = old_key[1] + soft * old_key[0]
        new_e = new_key[1] + soft * new_key[0]
        better = new_e < old_e - 1e-12 * max(1.0, abs(old_e))
    else:
        better = new_key[0] < old_key[0] or (
            new_key[0] == old_key[0] and new_key[1] < old_key[1] - 1e-12 * max(1.0, abs(old_key[1]))
        )
    if better:
        state.labels = new
        state.count = count1
        state.hard = new_key[0]
        state.seam = state.seam - s0 + s1
        return True
    return False


def run_expansion(
    problem: SegmentationProblem,
    labels0: np.ndarray,
    rng: np.random.Generator,
    max_sweeps: int,
    progress: Callable[[float, str], None] | None = None,
    restart: int = 0,
) -> RunResult:
    """One alpha-expansion run from ``labels0`` with random label orders per sweep."""
    state = _State(problem, labels0)
    history = [state.key()]
    accepted = 0
    sweeps = 0
    # Warm-up: while hard terms are violated, sweep with them softened to a
    # finite cost that grows tenfold per phase; then the exact energy.
    base = max(0.01 * problem.options.label_cost, 10.0 * float(np.median(problem.length)))
    phases: list[float | None] = [base, 10 * base, 100 * base] if state.hard else []
    phases.append(None)
    n_total = max_sweeps + len(phases) - 1
    for soft in phases:
        for sweep in range(max_sweeps if soft is None else max(1, max_sweeps // 2)):
            if soft is not None and state.hard == 0:
                break
            sweeps += 1
            changed = False
            order = rng.permutation(problem.L)
            for t, alpha in enumerate(order):
                if expansion_move(state, int(alpha), soft):
                    accepted += 1
                    changed = True
                    if soft is None:
                        history.append(state.key())
                if progress is not None and t % 64 == 0:
                    progress(min(1.0, (sweeps - 1 + t / problem.L) / n_total), f"sweep {sweeps}, energy {state.key()[1]:.4g}")
            if not changed:
                break
        if soft is not None:
            history.append(state.key())
    return RunResult(state.labels, state.energy(), history, sweeps, accepted, restart)


_SHARED_PROGRESS = None  # per-restart fractions, shared with forked workers


def _init_worker(shared) -> None:
    global _SHARED_PROGRESS
    _SHARED_PROGRESS = shared


def _restart_job(args):
    problem, seed, r, max_sweeps = args
    rng = np.random.default_rng([seed, r])
    init = greedy_labels(problem, rng if r > 0 else None, jitter=0.3 if r > 0 else 0.0)

    def prog(f, msg):
        if _SHARED_PROGRESS is not None:
            _SHARED_PROGRESS[r] = f

    res = run_expansion(problem, init, rng, max_sweeps, prog, restart=r)
    if _SHARED_PROGRESS is not None:
        _SHARED_PROGRESS[r] = 1.0
    return res


def minimize(
    problem: SegmentationProblem,
    options: ExpansionOptions = ExpansionOptions(),
    progress: Callable[[str, float, str], None] | None = None,
    labels0: np.ndarray | None = None,
) -> ExpansionResult:
    """Alpha-expansion with restarts; returns the lowest-energy run.

    Parameters
    ----------
    problem : SegmentationProblem
    options : ExpansionOptions
    progress : callable, optional
        ``progress(stage, fraction, message)``; restarts report as they finish
        (the first restart also reports within its sweeps when run in-process).
    labels0 : (m,) int64, optional
        Start every restart from this labeling (e.g. a previous job's).
    """
    runs: list[RunResult] = []
    if labels0 is not None or options.workers <= 1 or options.restarts == 1:
        for r in range(options.restarts):
            rng = np.random.default_rng([options.seed, r])
            init = labels0 if labels0 is not None else greedy_labels(problem, rng if r > 0 else None, 0.3 if r > 0 else 0.0)

            def prog(f, msg, r=r):
                if progress is not None:
                    progress("segment", (r + f) / options.restarts, f"restart {r + 1}/{options.restarts}: {msg}")

            runs.append(run_expansion(problem, init, rng, options.max_sweeps, prog, restart=r))
    else:
        ctx = mp.get_context("fork" if os.name == "posix" else "spawn")
        shared = ctx.Array("d", options.restarts, lock=False)
        with ProcessPoolExecutor(max_workers=options.workers, mp_context=ctx, initializer=_init_worker,
                                 initargs=(shared,)) as ex:
            futs = [ex.submit(_restart_job, (problem, options.seed, r, options.max_sweeps)) for r in range(options.restarts)]
            pending = set(futs)
            while pending:
                _done, pending = wait(pending, timeout=0.5)
                if progress is not None:
                    n_done = options.restarts - len(pending)
                    progress("segment", float(np.mean(shared[:])),
                             f"{n_done}/{options.restarts} restarts done")
            runs = [f.result() for f in futs]
    best = min(runs, key=lambda r: (r.energy.key(), r.restart))
    return ExpansionResult(best=best, runs=runs)
