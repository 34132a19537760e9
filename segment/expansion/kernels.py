"""Compiled kernels of the expansion moves (Sec. 5.2): mark codes, pair terms, regions.

Mark codes of a dual edge (i, j) with fine faces (fi, fj), cached per edge
for the current labeling (la = label of i, lb = label of j): whether fi is
marked in la (1), fj in lb (2), fj in la (4), fi in lb (8). "Marked" means a
member of that face set that is flipped or occluded there. A move to alpha
needs only these and each fine face's mark in alpha, scattered from alpha's
row of the face sets: no label-list search per move.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from segment.energy import _dot3, _find, _shell_fails_dots
from segment.geometry import group_by_key

# Mark codes of a dual edge (i, j) with fine faces (fi, fj), cached per edge
# for the current labeling (la = label of i, lb = label of j): whether fi is
# marked in la (1), fj in lb (2), fj in la (4), fi in lb (8). "Marked" means a
# member of that face set that is flipped or occluded there. An expansion
# move to alpha needs only these and each fine face's mark in alpha, which is
# scattered from alpha's row of the face sets: no label-list search per move.
_OWN_I, _OWN_J, _CROSS_J, _CROSS_I = 1, 2, 4, 8
EMPTY_MASK = np.zeros(0, dtype=np.bool_)
EMPTY_I64 = np.zeros(0, dtype=np.int64)
EMPTY_I32 = np.zeros(0, dtype=np.int32)


@nb.njit(cache=True)
def init_codes(ei, ej, labels, fei, fej, indptr, labs, marked, code):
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
def scatter_alpha(indptr, members, marked, alpha, amark, on):
    """amark[f] = 1 + marked for the fine members f of alpha (or back to 0)."""
    for p in range(indptr[alpha], indptr[alpha + 1]):
        amark[members[p]] = (1 + marked[p]) if on else 0


@nb.njit(cache=True)
def scatter_marks(marked_indptr, marked_members, alpha, amark, on):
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
    if marks or _shell_fails_dots(shell, eps, dla, dlb, tie, tje, ev):
        return w, 0.0
    return 0, cost


@nb.njit(cache=True, inline="always")
def split_pair(E00, E01, E10):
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
    if half <= E01 and half <= E10:
        a, b = -half, -half
    elif half > E01:
        a, b = -E01, E01 - E00
    else:
        a, b = E10 - E00, -E10
    return a, b, E01 - E00 - b, E10 - E00 - a


@nb.njit(cache=True)
def move_terms(e, node, labels, alpha, amark, code, ei, ej, fei, fej, ti, tj, D, shell, eps, no_seam,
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
        ev = (edge_vec[ed, 0], edge_vec[ed, 1], edge_vec[ed, 2]) if print_mode or shell == 3 else z3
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
            a, b, pc, qc = split_pair(E00, E01, E10)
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
def move_delta(switch, lni, lnj, h00, c00, h10, c10, h01, c01):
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
def apply_codes(e, switch, lni, lnj, code, amark, fei, fej):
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
def local_region(seeds, rings, fe_indptr, fe, ei, ej, amark, movable, labels, alpha, seen):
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


@nb.njit(cache=True)
def incident_edges(movers, fe_indptr, fe, seen):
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


@nb.njit(cache=True)
def takeover_pairs(labels, movable, count, face_indptr, face_labels):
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
