"""Exact minimum of the segmentation energy (Sec. 5.1, Eq. 5-7) by integer programming.

A reference for small instances (a few thousand faces, tens of labels), to
measure how far alpha-expansion (Sec. 5.2) is from the optimum; far too slow
for production sizes. The energy is the one :class:`segment.energy.SegmentationProblem`
evaluates, with every hard term a constraint instead of a large constant:

    minimise   sum_e w_e z_e + lambda sum_l y_l
    subject to sum_{l in L(f)} x_fl = 1                    every face f
               x_fl <= y_l                                 every allowed (f, l)
               x_il - x_jl <= z_e,  x_jl - x_il <= z_e     every dual edge e = (i, j), l in L(i) u L(j)
               x_ia + x_jb <= 1                            every (e, a, b) with a hard pairwise term
               x, y, z binary

``x_fl`` exists only for labels whose face set holds f (the unary term is
infinite otherwise), ``z_e`` is 1 exactly on seams (a labels-independent
seam cost ``w_e``: the edge length, times the hidden-seam weight where set),
``y_l`` marks used labels. Solved with SciPy's HiGHS MILP.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp


@dataclass
class ExactResult:
    """Outcome of :func:`exact_minimum`.

    Attributes
    ----------
    labels : (m,) int64 or None
        An optimal (or the best found) labeling; None if none was found.
    energy : float or None
        Its finite energy (seam + label cost); in "strict" mode only for a
        labeling with no hard violation.
    lower_bound : float or None
        HiGHS's dual bound on the finite energy (in "lexicographic" mode,
        among labelings with the minimal number of violations found).
    optimal : bool
        Solved to optimality (within ``mip_rel_gap``).
    status : str
        HiGHS's message.
    variables, constraints : int
        Size of the program.
    hard_violations : int or None
        Hard violations of ``labels`` (0 in "strict" mode; the proven
        minimum in "lexicographic" mode when ``optimal``).
    """

    labels: np.ndarray | None
    energy: float | None
    lower_bound: float | None
    optimal: bool
    status: str
    variables: int
    constraints: int
    hard_violations: int | None = None


def exact_minimum(
    problem,
    time_limit: float = 120.0,
    mip_rel_gap: float = 1e-6,
    hard: Literal["strict", "lexicographic"] = "strict",
    max_violations: int | None = None,
) -> ExactResult:
    """Solve the segmentation energy exactly (small instances only).

    Parameters
    ----------
    problem : SegmentationProblem
        With a labels-independent seam cost (shell "mold" or "mill").
    time_limit : float
        Seconds for HiGHS (per solve; "lexicographic" solves twice).
    mip_rel_gap : float
        Relative optimality gap at which HiGHS stops.
    hard : {"strict", "lexicographic"}
        "strict": hard pairwise terms are constraints (infeasible when no
        labeling satisfies them all). "lexicographic": the order
        alpha-expansion optimises, (hard violations, finite energy): first
        the fewest seam edges that violate a hard term (one indicator per
        edge), then the least finite energy with no more violations than that.
    max_violations : int, optional
        "lexicographic" only: skip the first solve and allow this many
        violating seam edges (e.g. as many as alpha-expansion left, to
        compare finite energies at equal footing).

    Returns
    -------
    ExactResult

    Raises
    ------
    ValueError
        For print mode, whose seam cost depends on the label pair (Eq. 18).
    """
    from scipy.optimize import LinearConstraint, milp

    if problem.options.kind == "overhang":
        raise ValueError("exact_minimum: expected a labels-independent seam cost (shell 'mold' or 'mill'), got 'print'")
    m, L = problem.m, problem.L
    indptr, labs = problem.face_indptr, problem.face_labels
    nnz = len(labs)
    ei, ej = problem.ei, problem.ej
    E = len(ei)
    owner = np.repeat(np.arange(m), np.diff(indptr))
    key = owner * L + labs  # sorted (the problem's CSR is by face, then label)
    X, Y, Z = 0, nnz, nnz + L
    nvar = nnz + L + E

    def pos(f, lab):
        k = f * L + lab
        p = np.searchsorted(key, k).clip(0, nnz - 1)
        return np.where(key[p] == k, p, -1)

    rows, cols, vals, lo, hi = [], [], [], [], []
    r = 0

    def add(rr, cc, vv, lb, ub, n_rows):
        nonlocal r
        rows.append(rr + r)
        cols.append(cc)
        vals.append(vv)
        lo.append(np.broadcast_to(lb, n_rows))
        hi.append(np.broadcast_to(ub, n_rows))
        r += n_rows

    # one label per face
    add(owner, X + np.arange(nnz), np.ones(nnz), 1.0, 1.0, m)
    # x_fl <= y_l
    k = np.arange(nnz)
    add(np.r_[k, k], np.r_[X + k, Y + labs], np.r_[np.ones(nnz), -np.ones(nnz)], -np.inf, 0.0, nnz)
    # seam indicators: for every edge and every label of either face
    deg_i, deg_j = np.diff(indptr)[ei], np.diff(indptr)[ej]
    for f_own, f_other, deg in ((ei, ej, deg_i), (ej, ei, deg_j)):
        e_rep = np.repeat(np.arange(E), deg)
        start = np.repeat(indptr[f_own], deg)
        off = np.arange(len(e_rep)) - np.repeat(np.cumsum(deg) - deg, deg)
        p_own = start + off
        p_oth = pos(f_other[e_rep], labs[p_own])
        n_rows = len(e_rep)
        rr = np.arange(n_rows)
        has = p_oth >= 0
        add(
            np.r_[rr, rr[has], rr],
            np.r_[X + p_own, X + p_oth[has], Z + e_rep],
            np.r_[np.ones(n_rows), -np.ones(int(has.sum())), -np.ones(n_rows)],
            -np.inf,
            0.0,
            n_rows,
        )
    # hard pairwise terms: every (a, b), a != b, of each edge
    cnt = deg_i * deg_j
    e_rep = np.repeat(np.arange(E), cnt)
    off = np.arange(len(e_rep)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    dj = np.repeat(deg_j, cnt)
    pa = np.repeat(indptr[ei], cnt) + off // dj
    pb = np.repeat(indptr[ej], cnt) + off % dj
    a, b = labs[pa], labs[pb]
    diff = a != b
    e_rep, pa, pb, a, b = e_rep[diff], pa[diff], pb[diff], a[diff], b[diff]
    hard_pair = problem.pairwise_hard(e_rep, a, b)
    nh = int(hard_pair.sum())
    rr = np.arange(nh)
    w = problem.seam_cost(np.arange(E), np.zeros(E, dtype=np.int64), np.ones(E, dtype=np.int64))
    c = np.concatenate([np.zeros(nnz), np.full(L, problem.options.label_cost), w])
    opts = {"time_limit": float(time_limit), "mip_rel_gap": float(mip_rel_gap)}
    if hard == "strict":
        add(np.r_[rr, rr], np.r_[X + pa[hard_pair], X + pb[hard_pair]], np.ones(2 * nh), -np.inf, 1.0, nh)
        A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r, nvar))
        res = milp(
            c,
            integrality=np.ones(nvar),
            bounds=(0, 1),
            constraints=LinearConstraint(A, np.concatenate(lo), np.concatenate(hi)),
            options=opts,
        )
    else:
        # one violation indicator per edge with a hard pair: x_ia + x_jb - v_e <= 1
        he_edges, v_of = np.unique(e_rep[hard_pair], return_inverse=True)
        V0 = nvar
        nvar += len(he_edges)
        add(
            np.r_[rr, rr, rr],
            np.r_[X + pa[hard_pair], X + pb[hard_pair], V0 + v_of],
            np.r_[np.ones(2 * nh), -np.ones(nh)],
            -np.inf,
            1.0,
            nh,
        )
        A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r, nvar))
        lo_, hi_ = np.concatenate(lo), np.concatenate(hi)
        c1 = np.r_[np.zeros(V0), np.ones(len(he_edges))]
        if max_violations is None:
            res1 = milp(
                c1, integrality=np.ones(nvar), bounds=(0, 1), constraints=LinearConstraint(A, lo_, hi_), options=opts
            )
        else:
            res1 = None
        if res1 is not None and res1.x is None:
            res = res1
        else:
            vmin = float(np.round(res1.fun)) if res1 is not None else float(max_violations)  # type: ignore[arg-type]
            cap = sp.csr_matrix(c1[None, :])
            A2 = sp.vstack([A, cap]).tocsr()
            res = milp(
                np.r_[c, np.zeros(len(he_edges))],
                integrality=np.ones(nvar),
                bounds=(0, 1),
                constraints=LinearConstraint(A2, np.r_[lo_, -np.inf], np.r_[hi_, vmin]),
                options=opts,
            )
            r += 1
            if res1 is not None and res1.status != 0:
                res.message = f"violations not proven minimal ({res1.message}); {res.message}"
                res.status = res1.status
    labels = None
    energy = None
    violations = None
    if res.x is not None:
        x = res.x[:nnz]
        best = np.maximum.reduceat(x, indptr[:-1])
        hit = np.flatnonzero(x >= best[owner] - 1e-9)
        first = hit[np.r_[True, owner[hit][1:] != owner[hit][:-1]]]
        labels = labs[first].astype(np.int64)
        en = problem.energy(labels)
        violations = en.hard_violations
        energy = en.seam + en.label_cost if (en.hard_violations == 0 or hard == "lexicographic") else None
    bound = getattr(res, "mip_dual_bound", None)
    return ExactResult(
        labels=labels,
        energy=energy,
        lower_bound=None if bound is None or not np.isfinite(bound) else float(bound),
        optimal=res.status == 0,
        status=str(res.message),
        variables=nvar,
        constraints=r,
        hard_violations=violations,
    )
