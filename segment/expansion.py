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

A move's terms come from one compiled pass over its edges that reads, per
edge, four cached mark bits of the current labeling (is each face marked in
each end's label) and each fine face's mark in alpha, scattered from alpha's
row of the face sets; accepted moves update the bits from the same scatter.
No per-face label list is searched during the moves.

Most moves to labels not in use are screened out exactly before they are
built (:func:`screen_moves`): with the label cost above the whole seam cost
such a move can only be accepted by healing violated edges worth more than a
label (a softened phase) or any (exact phase), or by taking over a piece.

A start with violated hard terms (a greedy cover rarely is feasible) is
first improved in warm-up phases where the hard terms cost a finite amount
that grows tenfold per phase, up to ten label costs (notes: "run the first sweep with the hard
terms softened and raise them afterwards"); the exact, monotone phase
follows. The history records the exact energy after each warm-up phase and
after every accepted exact move.
"""

from __future__ import annotations

import hashlib
import multiprocessing as mp
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Literal

import maxflow
import numba as nb
import numpy as np

from segment.constraints import seed_no_seam
from segment.energy import (
    Energy,
    SegmentationProblem,
    _dot3,
    _find,
    _shell_fails_dots,
)
from segment.geometry import group_by_key


@dataclass(frozen=True)
class ExpansionOptions:
    """Options of the optimizer.

    Attributes
    ----------
    restarts : int
        Independent runs with random label orders; the lowest energy wins
        (Sec. 5.2; default 4). Multilevel: each restart is a start, of which
        the ``refine`` best are refined.
    max_sweeps : int
        Sweeps over all labels per run at most (default 8); a run stops
        earlier when a sweep accepts no move.
    workers : int
        Processes for restarts (default 2).
    seed : int
        Base seed; restart r uses ``default_rng([seed, r])``.
    strategy : {"auto", "multilevel", "flat"}
        multilevel: restart 0 starts from the fine greedy cover, the others
        from expansion on clusters of about ``cluster_size`` faces
        (:mod:`segment.coarse`); the ``refine`` starts of lowest exact
        energy are then refined by sweeps restricted to faces within
        ``band_rings`` rings of a seam. flat: plain full-resolution
        expansion from greedy covers. auto (default): flat while faces x
        labels is at most ``auto_threshold``, else multilevel. Flat reaches
        fewer hard violations on small problems (bunny, 69k faces, 40
        directions, 4 restarts: 25 vs 35); above the threshold multilevel
        matches it much faster (bunny, 100 directions, 4 restarts: 23
        violations and finite energy 8006.687 vs 8006.915 in 5.6 s vs 34.8
        s; spot: equal; bench/bench_expansion.py) and is the only one that
        fits at 400k faces (54-63 s with the problem build, median 56 s).
    refine : int or None
        multilevel: how many of the restarts' starts are refined, those of
        lowest exact energy (default 2, one round on the default 2 workers;
        None: all). The others are returned unrefined. A trade-off, measured
        with the default 4 restarts: on the bunny at 400k faces x 600
        directions a refinement takes 15-25 s and a coarse start 10-12 s,
        and refining the best 2 gives the same best (41 violations) as
        refining all 4 (greedy start: 121, coarse: 46, 55, 41) in 54 s
        instead of 96 s; at 60k faces x 600 directions refining all gives
        15 violations in 38 s, the best 2 give 26 in 19 s (the start energy
        predicts the refined one poorly).
    cluster_size : int
        Faces per cluster at most (default 48).
    band_rings : int
        Width of the refinement band around seams, in face rings (default 4).
    polish_sweeps : int
        multilevel: full-resolution sweeps over all labels after the band
        refinement (default 0).
    screen : bool
        Skip expansion moves that cannot be accepted (:func:`worth_trying`;
        default True). The result is the same either way (tests); off only
        to check that.
    heal_limit : int or None
        Per sweep, try at most this many labels not in use among those that
        could heal a violated edge, the ones healing most first (default
        None: all of them).
    coarse_heal_limit : int or None
        The same on the coarse cluster graph (default 0: none). Clusters
        cannot follow the narrow valid seams that heal a violation: on the
        bunny at 400k faces, 2 of 4,996 such coarse moves were accepted, and
        they took 80% of the coarse time; the band refinement at full
        resolution tries them all.
    local_rings : int or None
        Multilevel refinement: a label not in use is tried as a local move,
        offered only to the faces of its set within this many face rings of
        the violated edges it may heal and of the pieces it may take over
        (every face of those pieces included), instead of its whole set
        within the band (default 16; None: whole sets), when that whole set
        has more than ``local_min`` faces (default 20,000; smaller moves are
        cheap anyway). Flat runs always use whole sets. A trade-off,
        measured: on the bunny at 400k faces x 600 directions one
        coarse-start refinement took 34 s instead of 494 s with 53
        violations either way; at 60k, restarts 0-3 took 95 s instead of
        about 400 s and the best reached 27 violations instead of 25; on the
        69k-face bunny with 40 directions (2 restarts) 30 violations instead
        of 26 (35 with ``local_min=0``).
    local_min : int
        See ``local_rings``.
    local_heal : {"first", "all"}
        Local moves that may only heal violated edges (no takeover) are tried
        in the first phase of the refinement only ("first", default) or in
        every phase. Measured on the bunny at 400k faces x 600 directions,
        six coarse starts refined: in every phase after the first, 0 of
        about 1,800-3,700 such moves per refinement were accepted (1 in the
        first); "first" gives the same six labelings with the refinement
        taking 18.0 s instead of 23.3 s on average. Whole-set moves (sets of
        at most ``local_min`` faces) are tried in every phase: on the 69k
        bunny those heal violations late.
    coarse_shell : {"none", "same"}
        Shell constraint of the coarse level. "mill" (default) drops Eq. 4
        there and keeps the marks: the fine edges along cluster boundaries
        zigzag, so their outward tangents fail Eq. 4 for almost any pair of
        directions, and a coarse level that counts those violations settles
        for fewer labels with hundreds of them, which the refinement cannot
        undo (bunny, 60k faces, 600 directions, restarts 1 and 3: 65 and 70
        violations after refinement with "same", 63 and 17 with "mill").
        The refinement always uses the problem's own constraint.
    """

    restarts: int = 4
    max_sweeps: int = 8
    workers: int = 2
    seed: int = 0
    strategy: Literal["auto", "multilevel", "flat"] = "auto"
    refine: int | None = 2
    cluster_size: int = 48
    band_rings: int = 4
    polish_sweeps: int = 0
    auto_threshold: float = 3e7
    screen: bool = True
    heal_limit: int | None = None
    coarse_heal_limit: int | None = 0
    local_rings: int | None = 16
    local_min: int = 20000
    local_heal: Literal["first", "all"] = "first"
    coarse_shell: Literal["same", "none"] = "none"

    def resolve(self, problem) -> str:
        """The strategy used on ``problem`` ("flat" or "multilevel")."""
        if self.strategy != "auto":
            return self.strategy
        return "flat" if problem.m * problem.L <= self.auto_threshold else "multilevel"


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
    restart : int
    refined : bool
        False for a multilevel start that was not among the ``refine`` best
        (its labels and energy are the start's).
    """

    labels: np.ndarray
    energy: Energy
    history: list = field(default_factory=list)
    sweeps: int = 0
    accepted: int = 0
    restart: int = 0
    refined: bool = True


@dataclass
class ExpansionResult:
    """Best of all restarts plus each restart's final energy.

    Attributes
    ----------
    best : RunResult
    runs : list of RunResult
        One per restart, in restart order.
    timings_s : dict
        Wall seconds per phase: "coarse" (the cluster problem), "starts" and
        "refine" (multilevel) or "restarts" (flat).
    """

    best: RunResult
    runs: list
    timings_s: dict = field(default_factory=dict)


def _gather(indptr: np.ndarray, data: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Concatenate CSR rows ``data[indptr[r]:indptr[r+1]]`` for r in rows."""
    starts, ends = indptr[rows], indptr[rows + 1]
    lens = ends - starts
    if lens.sum() == 0:
        return np.zeros(0, dtype=data.dtype)
    offs = np.repeat(starts - np.cumsum(np.r_[0, lens[:-1]]), lens)
    return data[np.arange(lens.sum()) + offs]


@nb.njit(cache=True)
def _uncover(take, indptr, labs, w, A, score, count):
    """Remove the faces ``take`` from every label's uncovered area and count."""
    for f in take:
        for p in range(indptr[f], indptr[f + 1]):
            lab = labs[p]
            count[lab] -= 1.0
            # exactly 0 once nothing is left, whatever the rounding
            score[lab] = score[lab] - w[p] * A[f] if count[lab] > 0 else 0.0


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
    fsets = problem.facesets
    A = problem.face_area
    # per label: marked-discounted uncovered area and uncovered face count,
    # decremented as faces get covered (each face's label list is read once)
    w = np.where(problem.face_label_marked, 0.1, 1.0)
    score = np.bincount(problem.face_labels, weights=w * np.repeat(A, np.diff(problem.face_indptr)),
                        minlength=problem.L)
    count = np.bincount(problem.face_labels, minlength=problem.L).astype(np.float64)
    labels = np.full(problem.m, -1, dtype=np.int64)
    remaining = np.ones(problem.m, dtype=bool)
    while remaining.any():
        s = score
        if rng is not None and jitter > 0:
            s = score * rng.uniform(1 - jitter, 1 + jitter, size=len(score))
        best = int(np.argmax(s))
        if s[best] <= 0:
            # zero-area leftovers: any set containing them
            best = int(np.argmax(count))
        faces = fsets.faces_of(best)
        take = faces[remaining[faces]]
        labels[take] = best
        remaining[take] = False
        _uncover(take, problem.face_indptr, problem.face_labels, w, A, score, count)
    return labels


# Mark codes of a dual edge (i, j) with fine faces (fi, fj), cached per edge
# for the current labeling (la = label of i, lb = label of j): whether fi is
# marked in la (1), fj in lb (2), fj in la (4), fi in lb (8). "Marked" means a
# member of that face set that is flipped or occluded there. An expansion
# move to alpha needs only these and each fine face's mark in alpha, which is
# scattered from alpha's row of the face sets: no label-list search per move.
_OWN_I, _OWN_J, _CROSS_J, _CROSS_I = 1, 2, 4, 8
_EMPTY_MASK = np.zeros(0, dtype=np.bool_)
_EMPTY_I64 = np.zeros(0, dtype=np.int64)
_EMPTY_I32 = np.zeros(0, dtype=np.int32)


@nb.njit(cache=True)
def _init_codes(ei, ej, labels, fei, fej, indptr, labs, marked, code):
    for e in range(ei.shape[0]):
        la, lb = labels[ei[e]], labels[ej[e]]
        fi, fj = fei[e], fej[e]
        c = 0
        for f, lab, bit in ((fi, la, _OWN_I), (fj, lb, _OWN_J), (fj, la, _CROSS_J), (fi, lb, _CROSS_I)):
            pos = _find(indptr, labs, f, lab)
            if pos >= 0 and marked[pos]:
                c |= bit
        code[e] = c


@nb.njit(cache=True)
def _scatter_alpha(indptr, members, marked, alpha, amark, on):
    """amark[f] = 1 + marked for the fine members f of alpha (or back to 0)."""
    for p in range(indptr[alpha], indptr[alpha + 1]):
        amark[members[p]] = (1 + marked[p]) if on else 0


@nb.njit(cache=True)
def _scatter_marks(marked_indptr, marked_members, alpha, amark, on):
    """amark[f] = 2 for the marked fine members f of alpha (or back to 0)."""
    for p in range(marked_indptr[alpha], marked_indptr[alpha + 1]):
        amark[marked_members[p]] = 2 if on else 0


@nb.njit(cache=True, inline="always")
def _term(la, lb, marks, touches, w, shell, eps, print_mode, dla, dlb, tie, tje, ev, cost, wgt):
    """(hard weight, finite cost) of one dual edge between labels la and lb
    given the four marks' union ``marks``; equal labels cost nothing.

    Scalars only: ``dla, dlb`` (the labels' directions), ``tie, tje`` (the
    outward tangents of the edge's faces, Eq. 4) and ``ev`` (the edge
    vector, print mode) are 3-tuples, ``cost`` the edge's length times its
    weight ``wgt``. A helper that takes the problem's arrays costs reference
    counting per call, which made the move kernel ten times slower.
    """
    if la == lb:
        return 0, 0.0
    if touches:
        return w, 0.0
    if print_mode:
        pa, pb = _dot3(ev, dla), _dot3(ev, dlb)
        return 0, (pa * pa + pb * pb) * wgt
    if marks or _shell_fails_dots(shell, eps, dla, dlb, tie, tje):
        return w, 0.0
    return 0, cost


@nb.njit(cache=True, inline="always")
def _split_pair(E00, E01, E10):
    """Graph form of a submodular pair term with E11 = 0 (E00 <= E01 + E10).

    E(x_i, x_j) = E00 + a x_i + b x_j + p (1 - x_i) x_j + q x_i (1 - x_j)
    with a + b = -E00 and p, q >= 0 (p: edge i -> j, q: edge j -> i). E00
    is split evenly between the ends where it can be, so a pair that is hard
    to cut either way (E00 = 0, E01 = E10 = h) gets no unaries at all. The
    textbook split a = E10 - E00, b = -E10, q = 0 puts +h and -h on the
    ends, flow the cut must route: with most pairs hard that made BK about
    fifty times slower in the soft phases.

    Returns
    -------
    a, b, p, q : float
    """
    half = 0.5 * E00
    if E01 >= half and E10 >= half:
        a, b = -half, -half
    elif E01 < half:
        a, b = -E01, E01 - E00
    else:
        a, b = E10 - E00, -E10
    return a, b, E01 - E00 - b, E10 - E00 - a


@nb.njit(cache=True)
def _move_terms(e, node, labels, alpha, amark, code, ei, ej, fei, fej, ti, tj, D, shell, eps, no_seam,
                edge_weight, length, edge_vec, print_mode, user_priority, hard_cost, k):
    """Graph terms of one expansion move and the exact terms for its check.

    For each dual edge of the move, with current labels (a, b) and alpha:
    E00 = V(a, b), E10 = V(alpha, b) (i switches), E01 = V(a, alpha) (j
    switches), as (hard weight, finite cost). Graph costs put ``hard_cost``
    times the weight for hard terms. Returns unaries u0, u1 (k,), the pair
    edges (pi, pj, cap i->j, rcap j->i) between movers (truncated where
    non-submodular, E00 split evenly between the ends where it can be), the
    local node ids of each edge's ends (-1: fixed) and the exact terms.
    """
    n = e.shape[0]
    use_ns = no_seam.shape[0] > 0
    use_w = edge_weight.shape[0] > 0
    z3 = (0.0, 0.0, 0.0)
    dal = (D[alpha, 0], D[alpha, 1], D[alpha, 2])
    u0 = np.zeros(k)
    u1 = np.zeros(k)
    lni = np.empty(n, dtype=np.int64)
    lnj = np.empty(n, dtype=np.int64)
    h00 = np.empty(n, dtype=np.int64)
    h10 = np.empty(n, dtype=np.int64)
    h01 = np.empty(n, dtype=np.int64)
    c00 = np.empty(n)
    c10 = np.empty(n)
    c01 = np.empty(n)
    pi = np.empty(n, dtype=np.int64)
    pj = np.empty(n, dtype=np.int64)
    cap = np.empty(n)
    rcap = np.empty(n)
    npair = 0
    for t in range(n):
        ed = e[t]
        i, j = ei[ed], ej[ed]
        ni, nj = node[i], node[j]
        lni[t], lnj[t] = ni, nj
        a, b = labels[i], labels[j]
        fi, fj = fei[ed], fej[ed]
        touches = use_ns and (no_seam[fi] or no_seam[fj])
        w = user_priority if touches else 1
        cd = code[ed]
        ai, aj = amark[fi] == 2, amark[fj] == 2
        tie = (ti[ed, 0], ti[ed, 1], ti[ed, 2]) if shell != 0 else z3
        tje = (tj[ed, 0], tj[ed, 1], tj[ed, 2]) if shell != 0 else z3
        ev = (edge_vec[ed, 0], edge_vec[ed, 1], edge_vec[ed, 2]) if print_mode else z3
        wgt = edge_weight[ed] if use_w else 1.0
        cost = length[ed] * wgt
        da = (D[a, 0], D[a, 1], D[a, 2])
        db = (D[b, 0], D[b, 1], D[b, 2])
        h, c = _term(a, b, cd != 0, touches, w, shell, eps, print_mode, da, db, tie, tje, ev, cost, wgt)
        h00[t], c00[t] = h, c
        E00 = hard_cost * h + c
        h, c = _term(alpha, b, ai or aj or (cd & (_CROSS_I | _OWN_J)) != 0, touches, w, shell, eps, print_mode,
                     dal, db, tie, tje, ev, cost, wgt)
        h10[t], c10[t] = h, c
        E10 = hard_cost * h + c
        h, c = _term(a, alpha, ai or aj or (cd & (_OWN_I | _CROSS_J)) != 0, touches, w, shell, eps, print_mode,
                     da, dal, tie, tje, ev, cost, wgt)
        h01[t], c01[t] = h, c
        E01 = hard_cost * h + c
        if ni >= 0 and nj >= 0:
            # truncation of non-submodular terms (E00 > E01 + E10, only where
            # the current labeling already pays a hard term): raise the smaller
            # of E01, E10 so fixing the violated edge keeps its full incentive
            excess = E00 - E01 - E10
            if excess > 0:
                if E01 <= E10:
                    E01 += excess
                else:
                    E10 += excess
            a, b, pc, qc = _split_pair(E00, E01, E10)
            u1[ni] += a
            u1[nj] += b
            # parallel edges (a coarse problem's fine edges between two
            # clusters, consecutive by construction) become one graph edge
            if npair > 0 and pi[npair - 1] == ni and pj[npair - 1] == nj:
                cap[npair - 1] += pc
                rcap[npair - 1] += qc
            elif npair > 0 and pi[npair - 1] == nj and pj[npair - 1] == ni:
                cap[npair - 1] += qc
                rcap[npair - 1] += pc
            else:
                pi[npair], pj[npair], cap[npair], rcap[npair] = ni, nj, pc, qc
                npair += 1
        elif ni >= 0:
            u0[ni] += E00
            u1[ni] += E10
        else:
            u0[nj] += E00
            u1[nj] += E01
    return u0, u1, pi[:npair], pj[:npair], cap[:npair], rcap[:npair], lni, lnj, h00, c00, h10, c10, h01, c01


@nb.njit(cache=True)
def _move_delta(switch, lni, lnj, h00, c00, h10, c10, h01, c01):
    """Exact change (hard weight, finite cost) of the move's edges if the
    movers with ``switch`` take alpha."""
    dh = 0
    dc = 0.0
    for t in range(lni.shape[0]):
        si = lni[t] >= 0 and switch[lni[t]]
        sj = lnj[t] >= 0 and switch[lnj[t]]
        if si and sj:
            dh -= h00[t]
            dc -= c00[t]
        elif si:
            dh += h10[t] - h00[t]
            dc += c10[t] - c00[t]
        elif sj:
            dh += h01[t] - h00[t]
            dc += c01[t] - c00[t]
    return dh, dc


@nb.njit(cache=True)
def _apply_codes(e, switch, lni, lnj, code, amark, fei, fej):
    """Update the mark codes of the move's edges after the switch."""
    for t in range(e.shape[0]):
        si = lni[t] >= 0 and switch[lni[t]]
        sj = lnj[t] >= 0 and switch[lnj[t]]
        if not (si or sj):
            continue
        mi, mj = amark[fei[e[t]]] == 2, amark[fej[e[t]]] == 2
        c = code[e[t]]
        if si:  # label of i is alpha now
            c = (c & ~(_OWN_I | _CROSS_J)) | (_OWN_I if mi else 0) | (_CROSS_J if mj else 0)
        if sj:
            c = (c & ~(_OWN_J | _CROSS_I)) | (_OWN_J if mj else 0) | (_CROSS_I if mi else 0)
        code[e[t]] = c


@nb.njit(cache=True)
def _local_region(seeds, rings, fe_indptr, fe, ei, ej, amark, movable, labels, alpha, seen):
    """Faces of alpha's set within ``rings`` dual rings of ``seeds``, walking
    only through members of alpha (``amark > 0``: the fine faces' marks in
    alpha, or a 0/1 mask of alpha's clusters) that may move (``movable``,
    empty: all).

    Returns
    -------
    movers : (k,) int64
        The region's faces not labelled alpha yet, increasing.
    footprint : (f,) int32
        The seeds, the walked faces and the walked faces' neighbours: the
        walk and the move's edges stay the same while none of these changes
        its label or band membership.
    """
    use_mv = movable.shape[0] > 0
    queue = np.empty(16, dtype=np.int64)
    n = 0
    for f in seeds:
        if not seen[f] and amark[f] > 0 and (not use_mv or movable[f]):
            seen[f] = True
            if n == queue.shape[0]:
                queue = np.concatenate((queue, np.empty(n, dtype=np.int64)))
            queue[n] = f
            n += 1
    head = 0
    for _ in range(rings):
        tail = n
        while head < tail:
            f = queue[head]
            head += 1
            for q in range(fe_indptr[f], fe_indptr[f + 1]):
                g = ej[fe[q]] if ei[fe[q]] == f else ei[fe[q]]
                if seen[g] or amark[g] == 0 or (use_mv and not movable[g]):
                    continue
                seen[g] = True
                if n == queue.shape[0]:
                    queue = np.concatenate((queue, np.empty(n, dtype=np.int64)))
                queue[n] = g
                n += 1
    # footprint: the seeds, the walked faces and their neighbours (at most
    # the seeds plus the walked faces' incidences); the region is the same
    # while none of these changes label or band
    cap = seeds.shape[0] + n
    for t in range(n):
        cap += fe_indptr[queue[t] + 1] - fe_indptr[queue[t]]
    foot = np.empty(cap, dtype=np.int32)
    nf = 0
    for f in seeds:
        if not seen[f]:
            seen[f] = True
            foot[nf] = f
            nf += 1
    for t in range(n):
        f = queue[t]
        for q in range(fe_indptr[f], fe_indptr[f + 1]):
            g = ej[fe[q]] if ei[fe[q]] == f else ei[fe[q]]
            if not seen[g]:
                seen[g] = True
                foot[nf] = g
                nf += 1
    for t in range(nf):
        seen[foot[t]] = False
    out = np.empty(n, dtype=np.int64)
    k = 0
    for t in range(n):
        f = queue[t]
        seen[f] = False
        if labels[f] != alpha:
            out[k] = f
            k += 1
        foot[nf] = f
        nf += 1
    return np.sort(out[:k]), foot[:nf]


@dataclass
class _Rejected:
    """A rejected move of one label, to skip its repetitions.

    ``key`` (:func:`_memo_key`) is checked once the movers and edges are
    known, with ``version``: no endpoint of the edges changed since. A move
    without explicit candidates also records ``early`` (phase, seeds digest
    or None for a whole-set move, alpha in use) and its ``footprint``: a
    local move's walked faces, seeds and their neighbours (see
    :func:`_local_region`); a whole-set move's fixed edge ends outside its
    movers (alpha's whole set is checked as well: its labels and band
    membership decide the movers). With none of them changed since
    ``version`` and the same vanishing pattern of the labels present among
    the movers (``count[present] == mcount`` equals ``vanish``), the movers,
    the edges and the cut are the same, so the move is skipped before any
    work.
    """

    key: tuple
    version: int
    early: tuple | None = None
    footprint: np.ndarray | None = None
    present: np.ndarray | None = None
    mcount: np.ndarray | None = None
    vanish: np.ndarray | None = None


class _State:
    """Labeling with per-label counts and per-edge mark codes for O(move)
    energy deltas."""

    def __init__(self, problem: SegmentationProblem, labels: np.ndarray):
        self.p = problem
        fine = problem.fine
        self.labels = labels.copy()
        self.node = np.full(problem.m, -1, dtype=np.int64)  # per-move scratch
        self.edge_seen = np.zeros(len(problem.ei), dtype=bool)  # per-move scratch
        self.seen = np.zeros(problem.m, dtype=bool)  # per-move scratch (local regions)
        # rejected-move memo: a move whose movers, their neighbourhood's labels,
        # the counts of the labels involved and the phase are all unchanged
        # since it was rejected gives the same cut and is rejected again
        self.version = 0  # accepted moves and band changes so far
        self.changed_at = np.zeros(problem.m, dtype=np.int64)  # version that last changed each face's label or band
        self.rejected: dict[int, _Rejected] = {}
        self.band: np.ndarray | None = None  # the band of the current sweep (refinement)
        self.amark = np.zeros(fine.m, dtype=np.uint8)  # per-move scratch: fine faces' marks in alpha
        self.cmark = np.zeros(problem.m if fine is not problem else 0, dtype=np.uint8)  # coarse members of alpha
        self.count = np.bincount(labels, minlength=problem.L)
        self.kargs = problem.edge_kernel_args()  # aligned with the problem's edges
        self.code = np.zeros(len(problem.ei), dtype=np.uint8)
        _init_codes(problem.ei, problem.ej, self.labels, self.kargs[0], self.kargs[1],
                    fine.face_indptr, fine.face_labels, fine.face_label_marked, self.code)
        en = problem.energy(self.labels)
        self.hard = problem.hard_score(self.labels)  # weighted: user constraints rank first
        self.seam = en.seam

    def key(self) -> tuple[int, float]:
        return (self.hard, self.seam + self.p.options.label_cost * int((self.count > 0).sum()))

    def set_band(self, band: np.ndarray) -> None:
        """A new sweep's band: faces whose membership flipped count as changed."""
        if self.band is not None:
            flipped = np.flatnonzero(band != self.band)
            if len(flipped):
                self.version += 1
                self.changed_at[flipped] = self.version
        self.band = band

    def energy(self) -> Energy:
        """The exact energy, hard violations counted unweighted."""
        return self.p.energy(self.labels)


@nb.njit(cache=True)
def _incident_edges(movers, fe_indptr, fe, seen):
    """Sorted distinct ids of the edges incident to ``movers``; ``seen`` is
    an all-False scratch mask over the edges and is left so. Sorts the ids
    when they are few, else scans the mask."""
    total = 0
    for f in movers:
        total += fe_indptr[f + 1] - fe_indptr[f]
    out = np.empty(total, dtype=np.int64)
    n = 0
    for f in movers:
        for q in range(fe_indptr[f], fe_indptr[f + 1]):
            e = fe[q]
            if not seen[e]:
                seen[e] = True
                out[n] = e
                n += 1
    if n * 16 < seen.shape[0]:
        out = np.sort(out[:n])
        for t in range(n):
            seen[out[t]] = False
        return out
    k = 0
    for e in range(seen.shape[0]):
        if seen[e]:
            seen[e] = False
            out[k] = e
            k += 1
    return out[:n]


def _memo_key(state: _State, alpha: int, soft: float | None, movers: np.ndarray, present: np.ndarray,
              vanish: np.ndarray) -> tuple:
    """What a move's outcome depends on besides its neighbourhood's labels:
    the phase, the movers (a 128-bit digest), the labels present among them
    and which of those could vanish (all their faces are movers: their
    label costs enter the cut and the acceptance), and whether alpha is in
    use. The counts themselves do not matter, so moves elsewhere that
    change a present label's count leave the memo valid."""
    h = hashlib.blake2b(movers.tobytes(), digest_size=16)
    h.update(present.tobytes())
    h.update(vanish.tobytes())
    return (soft, len(movers), h.digest(), bool(state.count[alpha] > 0))


def expansion_move(state: _State, alpha: int, soft: float | None = None, candidates: np.ndarray | None = None,
                   seeds: np.ndarray | None = None, rings: int = 0, movable: np.ndarray | None = None) -> bool:
    """Try one alpha-expansion; apply it if it lowers the exact energy.

    With ``soft`` set, hard terms cost ``soft`` each instead of infinity
    (the warm-up phases) and acceptance compares that softened energy.
    ``candidates`` (faces of alpha's set) restricts the move to those faces;
    default alpha's set within ``movable`` (the refinement band; default
    all). With ``seeds`` the move is local: the faces of alpha's set within
    ``rings`` rings of the seeds, through faces of the set that are
    ``movable``. Moves without explicit candidates remember their
    rejection and are skipped unbuilt while nothing they depend on changed
    (:class:`_Rejected`).

    Returns
    -------
    bool
        True if the move was accepted (the labeling changed).
    """
    p = state.p
    labels = state.labels
    node = state.node  # scratch, -1 everywhere between moves: no O(m) work per move
    fs = p.fine.facesets
    # early memo: a rejected move is skipped before any work while what
    # decides its region did not change (see _Rejected)
    early = foot = None
    whole = p.facesets.faces_of(alpha)
    in_use = bool(state.count[alpha] > 0)
    if seeds is not None:
        early = (soft, hashlib.blake2b(seeds.tobytes(), digest_size=16).digest(), in_use)
    elif candidates is None:
        early = (soft, None, in_use)
    last = state.rejected.get(alpha)
    if (early is not None and last is not None and last.early == early
            and (seeds is not None or len(whole) == 0 or state.changed_at[whole].max() <= last.version)
            and (len(last.footprint) == 0 or state.changed_at[last.footprint].max() <= last.version)
            and np.array_equal(state.count[last.present] == last.mcount, last.vanish)):
        return False
    # the fine faces' marks in alpha (2: marked); a local move on faces also
    # walks alpha's members (1: unmarked member)
    full = seeds is not None and p.fine is p
    if full:
        _scatter_alpha(fs.members_indptr, fs.members, fs.marked, alpha, state.amark, True)
    else:
        _scatter_marks(p.fine.marked_indptr, p.fine.marked_members, alpha, state.amark, True)
    movers = np.zeros(0, dtype=np.int64)
    try:
        if seeds is not None:
            if p.fine is p:
                member = state.amark
            else:  # clusters of alpha's set
                member = state.cmark
                member[whole] = 1
            movers, foot = _local_region(seeds, rings, p.fe_indptr, p.fe, p.ei, p.ej, member,
                                         _EMPTY_MASK if movable is None else movable, labels, alpha, state.seen)
            if member is state.cmark:
                member[whole] = 0
        else:
            fa = candidates
            if fa is None:  # alpha's set within the band
                fa = whole if movable is None else whole[movable[whole]]
            movers = fa[labels[fa] != alpha]
        if len(movers) == 0:
            if early is not None:
                state.rejected[alpha] = _Rejected((), state.version, early, _EMPTY_I32 if foot is None else foot,
                                                  _EMPTY_I64, _EMPTY_I64, _EMPTY_MASK)
            return False
        k = len(movers)
        node[movers] = np.arange(k)
        e = _incident_edges(movers, p.fe_indptr, p.fe, state.edge_seen)
        mlab = labels[movers]
        mcount = np.bincount(mlab, minlength=p.L)
        present = np.flatnonzero(mcount)
        all_moving = mcount[present] == state.count[present]  # labels whose every face is a mover
        vanish = present[all_moving & (present != alpha)]
        memo = _memo_key(state, alpha, soft, movers, present, vanish)
        last = state.rejected.get(alpha)
        if last is not None and last.key == memo and len(e) and max(
                state.changed_at[p.ei[e]].max(), state.changed_at[p.ej[e]].max()) <= last.version:
            return False
        u0, u1, pi, pj, cap, rcap, lni, lnj, h00, c00, h10, c10, h01, c01 = _move_terms(
            e, node, labels, alpha, state.amark, state.code, p.ei, p.ej, *state.kargs,
            float(p.big if soft is None else soft), k)
        if early is not None and foot is None:
            # a whole-set move's footprint beyond alpha's set: the fixed ends of its edges
            ends = np.concatenate((p.ei[e], p.ej[e]))
            foot = ends[node[ends] < 0].astype(np.int32)
        node[movers] = -1
        g = maxflow.Graph[float](k + 16, len(pi) + k)
        g.add_nodes(k)
        if len(pi):
            g.add_edges(pi, pj, np.maximum(cap, 0.0), np.maximum(rcap, 0.0))
        # label costs of labels that may vanish
        lam = p.options.label_cost
        if lam > 0 and len(vanish):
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
        rejected = _Rejected(memo, state.version)
        if early is not None:
            rejected = _Rejected(memo, state.version, early, foot, present, mcount[present], all_moving)
        if not switch.any():
            state.rejected[alpha] = rejected
            return False
        # exact energy change on the move's edges (every edge of a switching face is one)
        dh, ds = _move_delta(switch, lni, lnj, h00, c00, h10, c10, h01, c01)
        count1 = state.count - np.bincount(mlab[switch], minlength=p.L)
        count1[alpha] += int(switch.sum())
        old_key = state.key()
        new_key = (state.hard + dh, state.seam + ds + lam * int((count1 > 0).sum()))
        if soft is not None:
            old_e = old_key[1] + soft * old_key[0]
            new_e = new_key[1] + soft * new_key[0]
            better = new_e < old_e - 1e-12 * max(1.0, abs(old_e))
        else:
            better = new_key[0] < old_key[0] or (
                new_key[0] == old_key[0] and new_key[1] < old_key[1] - 1e-12 * max(1.0, abs(old_key[1]))
            )
        if better:
            _apply_codes(e, switch, lni, lnj, state.code, state.amark, state.kargs[0], state.kargs[1])
            labels[movers[switch]] = alpha
            state.version += 1
            state.changed_at[movers[switch]] = state.version
            state.count = count1
            state.hard = new_key[0]
            state.seam = state.seam + ds
            state.rejected.pop(alpha, None)
            return True
        state.rejected[alpha] = rejected
        return False
    finally:
        node[movers] = -1
        if full:
            _scatter_alpha(fs.members_indptr, fs.members, fs.marked, alpha, state.amark, False)
        else:
            _scatter_marks(p.fine.marked_indptr, p.fine.marked_members, alpha, state.amark, False)


def _grow_band(problem, band: np.ndarray, rings: int) -> np.ndarray:
    for _ in range(rings):
        grow = band.copy()
        grow[problem.ej[band[problem.ei]]] = True
        grow[problem.ei[band[problem.ej]]] = True
        band = grow
    return band


def seam_band(problem: SegmentationProblem, labels: np.ndarray, rings: int) -> np.ndarray:
    """(m,) bool: faces within ``rings`` dual-graph rings of a seam edge, and
    within ``16 * rings`` rings of a seam edge that violates a hard term (fixing
    those may need the seam to move further)."""
    seam = np.flatnonzero(labels[problem.ei] != labels[problem.ej])
    band = np.zeros(problem.m, dtype=bool)
    band[problem.ei[seam]] = True
    band[problem.ej[seam]] = True
    band = _grow_band(problem, band, rings)
    hard = seam[problem.pairwise_hard(seam, labels[problem.ei[seam]], labels[problem.ej[seam]])]
    if len(hard):
        hb = np.zeros(problem.m, dtype=bool)
        hb[problem.ei[hard]] = True
        hb[problem.ej[hard]] = True
        band |= _grow_band(problem, hb, 16 * rings)
    return band


@nb.njit(cache=True)
def _takeover_pairs(labels, movable, count, face_indptr, face_labels):
    """(label, piece) pairs, label != piece: label's set holds every face of
    the used label ``piece``, whose faces are all movable (an expansion of
    label could make piece vanish). Sorted by piece, then label."""
    m = labels.shape[0]
    L = count.shape[0]
    start, faces = group_by_key(L, labels, np.arange(m))
    ok = np.ones(L, dtype=np.bool_)
    for f in range(m):
        if not movable[f]:
            ok[labels[f]] = False
    cnt = np.zeros(L, dtype=np.int64)
    out_l = np.empty(16, dtype=np.int64)
    out_u = np.empty(16, dtype=np.int64)
    n_out = 0
    for u in range(L):
        if count[u] == 0 or not ok[u]:
            continue
        n = start[u + 1] - start[u]
        for idx in range(n):
            f = faces[start[u] + idx]
            alive = 0
            for p in range(face_indptr[f], face_indptr[f + 1]):
                lb = face_labels[p]
                if cnt[lb] == idx:
                    cnt[lb] = idx + 1
                    alive += 1
            if alive == 0:
                break
        f0 = faces[start[u]]
        for p in range(face_indptr[f0], face_indptr[f0 + 1]):
            lb = face_labels[p]
            if cnt[lb] == n and lb != u:
                if n_out == out_l.shape[0]:
                    out_l = np.concatenate((out_l, np.empty(n_out, dtype=np.int64)))
                    out_u = np.concatenate((out_u, np.empty(n_out, dtype=np.int64)))
                out_l[n_out] = lb
                out_u[n_out] = u
                n_out += 1
            cnt[lb] = 0
    return out_l[:n_out], out_u[:n_out]


@dataclass
class _Screen:
    """Per-label screen of a sweep: ``worth`` (L,) bool; with local moves,
    ``local`` (L,) bool marks the labels not in use that are worth trying,
    whose seeds (:meth:`seeds_of`) are the faces of the violated edges they
    may heal (CSR ``seed_indptr (L + 1,)``, ``seed_faces``) and of the pieces
    they may take over (CSR label -> pieces ``take_indptr``, ``take_pieces``;
    pieces' faces ``piece_start``, ``piece_faces``)."""

    worth: np.ndarray
    local: np.ndarray
    seed_indptr: np.ndarray
    seed_faces: np.ndarray
    take_indptr: np.ndarray | None = None
    take_pieces: np.ndarray | None = None
    piece_start: np.ndarray | None = None
    piece_faces: np.ndarray | None = None

    def takes(self, alpha: int) -> bool:
        """Whether alpha's local move may take over a piece."""
        return self.take_indptr is not None and bool(self.take_indptr[alpha + 1] > self.take_indptr[alpha])

    def seeds_of(self, alpha: int) -> np.ndarray:
        """Seed faces of alpha's local move: the faces of the violated edges
        it may heal and of the pieces it may take over."""
        out = self.seed_faces[self.seed_indptr[alpha] : self.seed_indptr[alpha + 1]]
        if self.take_indptr is not None and self.take_indptr[alpha + 1] > self.take_indptr[alpha]:
            ps = self.take_pieces[self.take_indptr[alpha] : self.take_indptr[alpha + 1]]
            out = np.concatenate([out] + [self.piece_faces[self.piece_start[u] : self.piece_start[u + 1]] for u in ps])
        return out


def worth_trying(problem: SegmentationProblem, state: _State, movable: np.ndarray | None,
                 heal_limit: int | None = None, soft: float | None = None) -> np.ndarray:
    """(L,) bool: labels whose expansion move could be accepted (see :func:`screen_moves`)."""
    return screen_moves(problem, state, movable, heal_limit, soft).worth


def screen_moves(problem: SegmentationProblem, state: _State, movable: np.ndarray | None,
                 heal_limit: int | None = None, soft: float | None = None, seeds: bool = False) -> _Screen:
    """(L,) bool: labels whose expansion move could be accepted.

    When the label cost exceeds the whole current seam cost, a move to a
    label not in use raises the finite energy by more than any seam it can
    save, so it can only be accepted if it heals a violated seam edge (one of
    the edge's faces takes alpha and the new pair is not a hard term) or if
    it takes over every face of a piece (that label vanishes). Every other
    move would be rejected: skipping it changes nothing but the time.

    Parameters
    ----------
    problem : SegmentationProblem
    state : _State
    movable : (m,) bool or None
        Faces the moves may change (the refinement band); None: all.
    heal_limit : int, optional
        Of the labels not in use that could heal a violated edge, keep only
        the ``heal_limit`` that could heal the most edges (a heuristic: the
        result may differ from trying them all). Takeovers are always kept.
    soft : float, optional
        The cost of a hard term in a warm-up phase. Then a new label must
        heal violations worth more than the label cost minus the whole seam:
        the energy after the move is at least lambda - seam - soft x (the
        weighted violated edges it could heal) above the current one, so
        labels that could heal too few are skipped too.
    seeds : bool
        Mark the labels not in use as local moves and list their seeds: the
        faces of the violated edges each may heal and the pieces each may
        take over (default False: no local moves).
    """
    p = problem
    lam = p.options.label_cost
    worth = state.count > 0
    no_local = np.zeros(p.L, dtype=bool)
    if not lam > state.seam * (1 + 1e-9) + 1e-12:
        worth[:] = True
        return _Screen(worth, no_local, np.zeros(p.L + 1, dtype=np.int64), np.zeros(0, dtype=np.int64))
    labels = state.labels
    # healing a violated seam edge
    e = np.flatnonzero(labels[p.ei] != labels[p.ej])
    e = e[p.pairwise_hard(e, labels[p.ei[e]], labels[p.ej[e]])]
    heals = np.zeros(p.L, dtype=np.int64)
    pair_l, pair_e = [], []
    if len(e) and heal_limit != 0:
        f, g = p.ei[e], p.ej[e]
        for side in (0, 1):
            x, other = (f, g) if side == 0 else (g, f)
            if movable is not None:
                keep = movable[x]
                ex, xx, oth = e[keep], x[keep], other[keep]
            else:
                ex, xx, oth = e, x, other
            lens = p.face_indptr[xx + 1] - p.face_indptr[xx]
            alpha = _gather(p.face_indptr, p.face_labels, xx)
            ee = np.repeat(ex, lens)
            lo = labels[p.ei[ee]] if side == 1 else alpha
            hi = alpha if side == 1 else labels[p.ej[ee]]
            heal = ~p.pairwise_hard(ee, lo, hi)
            # or alpha holds the other face too (movable): the edge stops being a seam
            o = np.repeat(oth, lens)
            member, _ = p.lookup(o, alpha)
            if movable is not None:
                member &= movable[o]
            ok = heal | member
            w = p.hard_weight(ee[ok])
            heals += np.bincount(alpha[ok], weights=w, minlength=p.L).astype(np.int64)
            if seeds:
                pair_l.append(alpha[ok])
                pair_e.append(ee[ok])
    need = 0.0 if soft is None else (lam - state.seam) / soft * (1 - 1e-9)
    healers = np.flatnonzero((heals > need) & (heals > 0) & ~worth)
    if heal_limit == 0:
        healers = healers[:0]
    elif heal_limit is not None and len(healers) > heal_limit:
        healers = healers[np.argsort(-heals[healers], kind="stable")[:heal_limit]]
    worth[healers] = True
    # taking over a whole piece
    take = np.zeros(p.L, dtype=bool)
    t_lab, t_piece = _takeover_pairs(labels, np.ones(p.m, dtype=np.bool_) if movable is None else movable,
                                     state.count, p.face_indptr, p.face_labels)
    take[t_lab] = True
    worth |= take
    local = worth & (state.count == 0) if seeds else np.zeros(p.L, dtype=bool)
    sl, sf = [], []
    if seeds and pair_l:
        pl, pe = np.concatenate(pair_l), np.concatenate(pair_e)
        keep = local[pl]
        pl, pe = pl[keep], pe[keep]
        sl += [pl, pl]
        sf += [p.ei[pe], p.ej[pe]]
    if sl:
        indptr, faces = group_by_key(p.L, np.concatenate(sl), np.concatenate(sf))
    else:
        indptr, faces = np.zeros(p.L + 1, dtype=np.int64), np.zeros(0, dtype=np.int64)
    scr = _Screen(worth, local, indptr, faces)
    if seeds:
        # a local takeover grows from every face of the pieces it may take over
        keep = local[t_lab]
        scr.take_indptr, scr.take_pieces = group_by_key(p.L, t_lab[keep], t_piece[keep])
        scr.piece_start, scr.piece_faces = group_by_key(p.L, labels, np.arange(p.m))
    return scr


def run_expansion(
    problem: SegmentationProblem,
    labels0: np.ndarray,
    rng: np.random.Generator,
    max_sweeps: int,
    progress: Callable[[float, str], None] | None = None,
    restart: int = 0,
    band_rings: int | None = None,
    screen: bool = True,
    heal_limit: int | None = None,
    local_rings: int | None = None,
    local_min: int = 0,
    local_heal: Literal["first", "all"] = "all",
) -> RunResult:
    """One alpha-expansion run from ``labels0`` with random label orders per sweep.

    With ``band_rings`` set, every sweep only moves faces within that many
    rings of a seam of the labeling at the sweep's start (refinement).

    Moves that cannot be accepted are not built (:func:`worth_trying`): with
    a label cost above the whole seam cost, a label not in use pays off only
    by healing a violated edge or by taking over a whole piece. With
    ``local_rings`` set, such a move is local when alpha's whole set (within
    the band) has more than ``local_min`` faces: it only offers alpha to the
    faces of its set within that many rings (of the problem's graph) of the
    violated edges it may heal and of the pieces it may take over. With
    ``local_heal="first"`` a local move that may only heal (no takeover) is
    tried in the first phase only.
    """
    state = _State(problem, labels0)
    local = screen and local_rings is not None
    history = [state.key()]
    accepted = 0
    sweeps = 0
    skipped = 0
    # Warm-up: while hard terms are violated, sweep with them softened to a
    # finite cost that grows tenfold per phase; then the exact energy.
    base = max(0.01 * problem.options.label_cost, 10.0 * float(np.median(problem.length)))
    # the last soft phase makes a violation dearer than a label, so the exact
    # phase does not start from a labeling that saved labels by breaking seams
    top = max(1000 * base, 10 * problem.options.label_cost)
    phases: list[float | None] = []
    if state.hard:
        c = base
        while c < top:
            phases.append(c)
            c *= 10
        phases.append(top)
    phases.append(None)
    n_total = max_sweeps + len(phases) - 1
    for phase, soft in enumerate(phases):
        for sweep in range(max_sweeps if soft is None else max(1, max_sweeps // 2)):
            if soft is not None and state.hard == 0:
                break
            sweeps += 1
            changed = False
            order = rng.permutation(problem.L)
            movable = None
            if band_rings is not None:
                movable = seam_band(problem, state.labels, band_rings)
                state.set_band(movable)
            scr = screen_moves(problem, state, movable, heal_limit, soft, local) if screen else None
            worth = scr.worth if screen else np.ones(problem.L, dtype=bool)
            for t, alpha in enumerate(order):
                if not worth[alpha]:
                    skipped += 1
                    continue
                is_local = False
                if local and scr.local[alpha]:  # local when alpha's set within the band is large
                    whole = problem.facesets.faces_of(alpha)
                    is_local = (len(whole) if movable is None else np.count_nonzero(movable[whole])) > local_min
                if is_local:
                    if phase > 0 and local_heal == "first" and not scr.takes(int(alpha)):
                        skipped += 1
                        continue
                    moved = expansion_move(state, int(alpha), soft, seeds=scr.seeds_of(int(alpha)), rings=local_rings,
                                           movable=movable)
                else:  # alpha's set within the band
                    moved = expansion_move(state, int(alpha), soft, movable=movable)
                if moved:
                    accepted += 1
                    changed = True
                    if screen:
                        scr = screen_moves(problem, state, movable, heal_limit, soft, local)
                        worth = scr.worth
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
_WORKER_DATA = None  # (problem, coarse problem or None), inherited by forked workers


def _init_worker(shared, problem, coarse) -> None:
    global _SHARED_PROGRESS, _WORKER_DATA
    _SHARED_PROGRESS = shared
    _WORKER_DATA = (problem, coarse)


@dataclass
class _Start:
    """A multilevel restart's start labeling, before refinement."""

    labels: np.ndarray  # (m,) int64, no-seam regions seeded
    energy: Energy
    rng: np.random.Generator  # the restart's generator, continued by the refinement
    history: list
    sweeps: int
    accepted: int
    restart: int


def coarse_problem(problem: SegmentationProblem, options: ExpansionOptions):
    """The cluster problem of the multilevel coarse level (:mod:`segment.coarse`),
    with the coarse level's shell constraint (``options.coarse_shell``)."""
    from segment.coarse import CoarseProblem, cluster_faces

    relax = options.coarse_shell == "none" and problem.options.shell != "none"
    base = problem.with_options(shell="none") if relax else problem
    return CoarseProblem(base, cluster_faces(problem, options.cluster_size))


def multilevel_start(
    problem: SegmentationProblem,
    options: ExpansionOptions,
    rng: np.random.Generator,
    restart: int,
    progress: Callable[[float, str], None] | None = None,
    coarse=None,
) -> _Start:
    """A multilevel restart's start: the fine greedy cover (restart 0) or
    expansion on the coarse cluster graph from a jittered greedy cover of
    the clusters (the others).

    The greedy cover finds the ideal decompositions of simple shapes (two
    hemispheres of a sphere) that clusters straddling their boundary cannot
    express; the coarse level explores globally at a fraction of the cost
    and, on large meshes, starts the refinement much closer to the optimum
    (bunny, 400k faces, 600 directions: 25-55 violations after refinement
    from seven coarse starts, 93 and 121 from jittered and plain greedy
    covers). The coarse energies are exact fine energies (see
    :mod:`segment.coarse`) of the coarse level's constraint
    (``coarse_shell``); when that is the problem's own, the history is
    monotone like a flat run's, otherwise it starts with the refinement.
    ``coarse`` is :func:`coarse_problem` (built here when None).
    """
    hist: list = []
    sweeps = accepted = 0
    if restart == 0:
        labels0 = greedy_labels(problem)
    else:
        if coarse is None:
            coarse = coarse_problem(problem, options)
        init_c = greedy_labels(coarse, rng, 0.3)
        rc = run_expansion(coarse, init_c, rng, options.max_sweeps, progress, restart, screen=options.screen,
                           heal_limit=options.coarse_heal_limit)
        labels0 = coarse.expand(rc.labels)
        # a relaxed coarse energy is not the problem's: only the refinement's history counts then
        hist = list(rc.history) if coarse.options.shell == problem.options.shell else []
        sweeps, accepted = rc.sweeps, rc.accepted
    labels0 = seed_no_seam(problem, labels0)
    return _Start(labels0, problem.energy(labels0), rng, hist, sweeps, accepted, restart)


def multilevel_refine(
    problem: SegmentationProblem,
    options: ExpansionOptions,
    start: _Start,
    progress: Callable[[float, str], None] | None = None,
) -> RunResult:
    """Refinement of a start: sweeps restricted to faces within
    ``band_rings`` rings of a seam (local moves for new labels, see
    :class:`ExpansionOptions`), then ``polish_sweeps`` full-resolution
    sweeps."""

    def sub(lo, hi):
        return None if progress is None else (lambda f, msg: progress(lo + (hi - lo) * f, msg))

    rng = start.rng
    span = 1.0 if options.polish_sweeps == 0 else 0.6
    rf = run_expansion(problem, start.labels, rng, options.max_sweeps, sub(0.0, span), start.restart,
                       band_rings=options.band_rings, screen=options.screen, heal_limit=options.heal_limit,
                       local_rings=options.local_rings, local_min=options.local_min, local_heal=options.local_heal)
    hist = start.history + list(rf.history)
    sweeps, accepted = start.sweeps + rf.sweeps, start.accepted + rf.accepted
    if options.polish_sweeps:
        # full-resolution sweeps without the band: moves that need a seam to travel further
        rf = run_expansion(problem, rf.labels, rng, options.polish_sweeps, sub(span, 1.0), start.restart,
                           screen=options.screen, heal_limit=options.heal_limit, local_rings=options.local_rings,
                           local_min=options.local_min, local_heal=options.local_heal)
        hist, sweeps, accepted = hist + list(rf.history), sweeps + rf.sweeps, accepted + rf.accepted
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
        start = _Start(labels0, problem.energy(labels0), rng, [], 0, 0, restart)
    return multilevel_refine(problem, options, start, sub(0.5, 1.0))


def _flat_restart(problem, options, r, progress=None, labels0=None) -> RunResult:
    rng = np.random.default_rng([options.seed, r])
    init = labels0 if labels0 is not None else greedy_labels(problem, rng if r > 0 else None, 0.3 if r > 0 else 0.0)
    init = seed_no_seam(problem, init)
    return run_expansion(problem, init, rng, options.max_sweeps, progress, restart=r, screen=options.screen,
                         heal_limit=options.heal_limit)


def _job_span(job) -> tuple[int, float, float]:
    """(restart, lo, hi): the part of its restart's progress a job covers."""
    kind, arg, _ = job
    if kind == "refine":
        return arg.restart, 0.5, 1.0
    return arg, 0.0, 0.5 if kind == "start" else 1.0


def _run_job(job, problem, coarse, prog):
    """One job: ("flat", r, options), ("start", r, options) or ("refine", start, options)."""
    kind, arg, options = job
    if kind == "flat":
        return _flat_restart(problem, options, arg, prog)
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
    are returned as they are (``refined=False``). With ``labels0`` every
    restart refines it. Restarts run in ``options.workers`` processes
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
    if labels0 is not None:
        runs = []
        for r in range(R):

            def prog(f, msg, r=r):
                if progress is not None:
                    progress("segment", (r + f) / R, f"restart {r + 1}/{R}: {msg}")

            rng = np.random.default_rng([options.seed, r])
            runs.append(multilevel_run(problem, options, rng, r, prog, labels0) if multilevel
                        else _flat_restart(problem, options, r, prog, labels0))
        return ExpansionResult(best=min(runs, key=lambda x: (x.energy.key(), x.restart)), runs=runs)
    timings: dict = {}
    t0 = time.perf_counter()
    coarse = coarse_problem(problem, options) if multilevel and R > 1 else None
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

                out.append(_run_job(job, problem, coarse, prog))
                prog(1.0, "done")
            return out

        runs = _staged(options, multilevel, run_jobs, frac, timings)
    else:
        ctx = mp.get_context("fork" if os.name == "posix" else "spawn")
        shared = ctx.Array("d", R, lock=False)
        with ProcessPoolExecutor(max_workers=options.workers, mp_context=ctx, initializer=_init_worker,
                                 initargs=(shared, problem, coarse)) as ex:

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

            runs = _staged(options, multilevel, run_jobs, frac, timings, sync)
    best = min(runs, key=lambda x: (x.energy.key(), x.restart))
    return ExpansionResult(best=best, runs=runs, timings_s=timings)


def _staged(options, multilevel, run_jobs, frac, timings, sync=None) -> list:
    """The restarts' jobs: flat runs, or multilevel starts, then the
    refinement of the ``options.refine`` best starts; phase times go to
    ``timings``."""
    R = options.restarts
    t = time.perf_counter()
    if not multilevel:
        runs = run_jobs([("flat", r, options) for r in range(R)], "restarts")
        timings["restarts"] = time.perf_counter() - t
        return runs
    starts = run_jobs([("start", r, options) for r in range(R)], "starts")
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
