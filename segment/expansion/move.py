"""One alpha-expansion move with label costs, built and cut with PyMaxflow (Sec. 5.2)."""

from __future__ import annotations

import hashlib

import maxflow
import numpy as np

from segment.expansion.kernels import (
    EMPTY_I32,
    EMPTY_I64,
    EMPTY_MASK,
    apply_codes,
    incident_edges,
    local_region,
    move_delta,
    move_terms,
    scatter_alpha,
    scatter_marks,
)
from segment.expansion.state import Rejected, State, memo_key


def expansion_move(state: State, alpha: int, soft: float | None = None, candidates: np.ndarray | None = None,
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
    (:class:`Rejected`).

    Returns
    -------
    bool
        True if the move was accepted (the labeling changed).
    """
    p = state.p
    whole = p.facesets.faces_of(alpha)
    early = _early_key(state, alpha, soft, seeds, candidates)
    if early is not None and _skip_early(state, alpha, early, whole, seeds is not None):
        return False
    # the fine faces' marks in alpha (2: marked); a local move on faces also
    # walks alpha's members (1: unmarked member)
    full = seeds is not None and p.fine is p
    _scatter(state, alpha, full, True)
    movers = EMPTY_I64
    try:
        movers, foot = _movers(state, alpha, whole, candidates, seeds, rings, movable)
        if len(movers) == 0:
            if early is not None:
                state.rejected[alpha] = Rejected((), state.version, early, EMPTY_I32 if foot is None else foot,
                                                 EMPTY_I64, EMPTY_I64, EMPTY_MASK)
            return False
        return _cut_and_apply(state, alpha, soft, movers, early, foot)
    finally:
        state.node[movers] = -1
        _scatter(state, alpha, full, False)


def _early_key(state: State, alpha: int, soft: float | None, seeds: np.ndarray | None,
               candidates: np.ndarray | None) -> tuple | None:
    """What decides a move's region: (phase, seeds digest or None, alpha in use);
    None for a move on explicit candidates (never skipped early)."""
    in_use = bool(state.count[alpha] > 0)
    if seeds is not None:
        return (soft, hashlib.blake2b(seeds.tobytes(), digest_size=16).digest(), in_use)
    if candidates is None:
        return (soft, None, in_use)
    return None


def _skip_early(state: State, alpha: int, early: tuple, whole: np.ndarray, local: bool) -> bool:
    """The last rejection of alpha still holds: same key, alpha's set (whole-set
    moves) and the footprint unchanged, same vanishing pattern (see :class:`Rejected`)."""
    last = state.rejected.get(alpha)
    if last is None or last.footprint is None or last.vanish is None:
        return False
    return (last.early == early
            and (local or len(whole) == 0 or state.changed_at[whole].max() <= last.version)
            and (len(last.footprint) == 0 or state.changed_at[last.footprint].max() <= last.version)
            and bool(np.array_equal(state.count[last.present] == last.mcount, last.vanish)))


def _scatter(state: State, alpha: int, full: bool, on: bool) -> None:
    """Set (or clear) alpha's marks in ``state.amark``: every member (``full``,
    local moves on faces) or the marked members only."""
    p = state.p
    if full:
        fs = p.fine.facesets
        scatter_alpha(fs.members_indptr, fs.members, fs.marked, alpha, state.amark, on)
    else:
        scatter_marks(p.fine.marked_indptr, p.fine.marked_members, alpha, state.amark, on)


def _movers(state: State, alpha: int, whole: np.ndarray, candidates: np.ndarray | None, seeds: np.ndarray | None,
            rings: int, movable: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """The faces that may switch to alpha, and a local move's footprint (else None)."""
    p, labels = state.p, state.labels
    if seeds is not None:
        if p.fine is p:
            member = state.amark
        else:  # clusters of alpha's set
            member = state.cmark
            member[whole] = 1
        movers, foot = local_region(seeds, rings, p.fe_indptr, p.fe, p.ei, p.ej, member,
                                    EMPTY_MASK if movable is None else movable, labels, alpha, state.seen)
        if member is state.cmark:
            member[whole] = 0
        return movers, foot
    fa = candidates
    if fa is None:  # alpha's set within the band
        fa = whole if movable is None else whole[movable[whole]]
    return fa[labels[fa] != alpha], None


def _cut_and_apply(state: State, alpha: int, soft: float | None, movers: np.ndarray, early: tuple | None,
                   foot: np.ndarray | None) -> bool:
    """Build the move's graph over ``movers``, cut it, and apply the switch if it
    lowers the (softened) energy; remember a rejection."""
    p, labels, node = state.p, state.labels, state.node
    k = len(movers)
    node[movers] = np.arange(k)
    e = incident_edges(movers, p.fe_indptr, p.fe, state.edge_seen)
    mlab = labels[movers]
    mcount = np.bincount(mlab, minlength=p.L)
    present = np.flatnonzero(mcount)
    all_moving = mcount[present] == state.count[present]  # labels whose every face is a mover
    vanish = present[all_moving & (present != alpha)]
    memo = memo_key(state, alpha, soft, movers, present, vanish)
    last = state.rejected.get(alpha)
    if last is not None and last.key == memo and len(e) and max(
            state.changed_at[p.ei[e]].max(), state.changed_at[p.ej[e]].max()) <= last.version:
        return False
    u0, u1, pi, pj, cap, rcap, lni, lnj, h00, c00, h10, c10, h01, c01 = move_terms(
        e, node, labels, alpha, state.amark, state.code, p.ei, p.ej, *state.kargs,
        float(p.big if soft is None else soft), k)
    if early is not None and foot is None:
        # a whole-set move's footprint beyond alpha's set: the fixed ends of its edges
        ends = np.concatenate((p.ei[e], p.ej[e]))
        foot = ends[node[ends] < 0].astype(np.int32)
    node[movers] = -1
    switch = _min_cut(p, k, pi, pj, cap, rcap, u0, u1, mlab, vanish)
    rejected = Rejected(memo, state.version)
    if early is not None:
        rejected = Rejected(memo, state.version, early, foot, present, mcount[present], all_moving)
    if not switch.any():
        state.rejected[alpha] = rejected
        return False
    # exact energy change on the move's edges (every edge of a switching face is one)
    dh, ds = move_delta(switch, lni, lnj, h00, c00, h10, c10, h01, c01)
    count1 = state.count - np.bincount(mlab[switch], minlength=p.L)
    count1[alpha] += int(switch.sum())
    old_key = state.key()
    new_key = (state.hard + dh, state.seam + ds + p.options.label_cost * int((count1 > 0).sum()))
    if not _better(old_key, new_key, soft):
        state.rejected[alpha] = rejected
        return False
    apply_codes(e, switch, lni, lnj, state.code, state.amark, state.kargs[0], state.kargs[1])
    labels[movers[switch]] = alpha
    state.version += 1
    state.changed_at[movers[switch]] = state.version
    state.count = count1
    state.hard = new_key[0]
    state.seam = state.seam + ds
    state.rejected.pop(alpha, None)
    return True


def _min_cut(p, k: int, pi, pj, cap, rcap, u0, u1, mlab: np.ndarray, vanish: np.ndarray) -> np.ndarray:
    """(k,) bool: which movers switch to alpha in the minimum cut. Labels that
    may vanish get an auxiliary node paying the label cost while any of their
    faces keeps them (Delong et al. 2012)."""
    g = maxflow.Graph[float](k + 16, len(pi) + k)
    g.add_nodes(k)
    if len(pi):
        g.add_edges(pi, pj, np.maximum(cap, 0.0), np.maximum(rcap, 0.0))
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
    return g.get_grid_segments(np.arange(k))


def _better(old_key: tuple[int, float], new_key: tuple[int, float], soft: float | None) -> bool:
    """Whether ``new_key`` improves on ``old_key``: lexicographically (hard
    violations, finite energy), or by the softened energy in a warm-up phase."""
    if soft is not None:
        old_e = old_key[1] + soft * old_key[0]
        new_e = new_key[1] + soft * new_key[0]
        return new_e < old_e - 1e-12 * max(1.0, abs(old_e))
    return new_key[0] < old_key[0] or (
        new_key[0] == old_key[0] and new_key[1] < old_key[1] - 1e-12 * max(1.0, abs(old_key[1])))
