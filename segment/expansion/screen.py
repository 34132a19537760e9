"""Screening of expansion moves: which labels could be accepted at all, and the
seeds of local moves; the refinement band around seams."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from segment.energy import SegmentationProblem
from segment.expansion.kernels import takeover_pairs
from segment.expansion.state import State
from segment.geometry import group_by_key, grow_rings


def _gather(indptr: np.ndarray, data: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Concatenate CSR rows ``data[indptr[r]:indptr[r+1]]`` for r in rows."""
    starts, ends = indptr[rows], indptr[rows + 1]
    lens = ends - starts
    if lens.sum() == 0:
        return np.zeros(0, dtype=data.dtype)
    offs = np.repeat(starts - np.cumsum(np.r_[0, lens[:-1]]), lens)
    return data[np.arange(lens.sum()) + offs]


def seam_band(problem: SegmentationProblem, labels: np.ndarray, rings: int) -> np.ndarray:
    """(m,) bool: faces within ``rings`` dual-graph rings of a seam edge, and
    within ``16 * rings`` rings of a seam edge that violates a hard term (fixing
    those may need the seam to move further)."""
    seam = np.flatnonzero(labels[problem.ei] != labels[problem.ej])
    band = np.zeros(problem.m, dtype=bool)
    band[problem.ei[seam]] = True
    band[problem.ej[seam]] = True
    band = grow_rings(band, problem.ei, problem.ej, rings)
    hard = seam[problem.pairwise_hard(seam, labels[problem.ei[seam]], labels[problem.ej[seam]])]
    if len(hard):
        hb = np.zeros(problem.m, dtype=bool)
        hb[problem.ei[hard]] = True
        hb[problem.ej[hard]] = True
        band |= grow_rings(hb, problem.ei, problem.ej, 16 * rings)
    return band


@dataclass
class Screen:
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


def worth_trying(problem: SegmentationProblem, state: State, movable: np.ndarray | None,
                 heal_limit: int | None = None, soft: float | None = None) -> np.ndarray:
    """(L,) bool: labels whose expansion move could be accepted (see :func:`screen_moves`)."""
    return screen_moves(problem, state, movable, heal_limit, soft).worth


def screen_moves(problem: SegmentationProblem, state: State, movable: np.ndarray | None,
                 heal_limit: int | None = None, soft: float | None = None, seeds: bool = False) -> Screen:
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
    state : State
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
        return Screen(worth, no_local, np.zeros(p.L + 1, dtype=np.int64), np.zeros(0, dtype=np.int64))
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
    t_lab, t_piece = takeover_pairs(labels, np.ones(p.m, dtype=np.bool_) if movable is None else movable,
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
    scr = Screen(worth, local, indptr, faces)
    if seeds:
        # a local takeover grows from every face of the pieces it may take over
        keep = local[t_lab]
        scr.take_indptr, scr.take_pieces = group_by_key(p.L, t_lab[keep], t_piece[keep])
        scr.piece_start, scr.piece_faces = group_by_key(p.L, labels, np.arange(p.m))
    return scr
