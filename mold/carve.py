"""Carve overlapping mold pieces apart (Sec. 8.1; not in the paper).

Each piece is its segment swept along its direction to a back, and two
sweeps whose seams are fine can still cross farther out, where curved seams
or long sweeps bring them together. Where two pieces a and b overlap, one of
them can give up the shared volume: a - b or b - a (manifold3d booleans).
The union of the pieces, and so the cavity they enclose, stays the same.
A carve is kept only when the carved piece stays one body and at least one
of the two can then be pulled off the other along its direction (the exact
test of :func:`mold.removal.blocked_by`), preferring carves after which
neither blocks the other; the removal order over all pieces is checked
afterwards from the solids, as before.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mold.pieces import OVERLAP_TOLERANCE, Solid, shell_volumes, to_manifold
from mold.removal import blocked_by


@dataclass(frozen=True)
class Carving:
    """Pieces after carving.

    Attributes
    ----------
    solids : list of Solid
        One per segment, carved where that resolved an overlap.
    carved : list of dict
        ``{"piece": a, "by": b, "volume": v}`` per carve kept (a lost the
        volume v it shared with b).
    """

    solids: list[Solid]
    carved: list


def _solid(m) -> Solid:
    mesh = m.to_mesh()
    return Solid(np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3].copy(),
                 np.asarray(mesh.tri_verts, dtype=np.int64).copy())


def _bodies(s: Solid) -> int:
    return int((shell_volumes(s.V, s.F) > 0).sum())


def carve_overlaps(solids: list[Solid], directions: np.ndarray, overlaps: list[dict], diag: float,
                   accept: Callable[[list[Solid]], bool] | None = None) -> Carving:
    """Resolve the listed overlaps by carving, largest first (see the module docstring).

    Parameters
    ----------
    solids : list of Solid
        Closed, outward pieces.
    directions : (k, 3) float64
        Pull direction of each piece.
    overlaps : list of dict
        ``{"pieces": [a, b], "volume": v}``.
    diag : float
        The cast's bbox diagonal (the removal test's tolerances scale with it).
    accept : callable, optional
        ``accept(solids)`` after each carve: False undoes it (the caller's
        check that the assembled pieces still enclose the cast exactly; a
        carve next to the cavity can open float32 gaps between pieces).

    Returns
    -------
    Carving
    """
    out = list(solids)
    carved = []
    for o in sorted(overlaps, key=lambda o: -o["volume"]):
        a, b = o["pieces"]
        best, best_rank = None, 0
        for x, y in ((a, b), (b, a)):
            ma, mb = to_manifold(out[x]), to_manifold(out[y])
            if (ma ^ mb).volume() <= OVERLAP_TOLERANCE * diag**3:
                best = None  # an earlier carve already parted them
                break
            cut = _solid(ma - mb)
            if len(cut.F) == 0 or _bodies(cut) != _bodies(out[x]):
                continue
            free_x = not blocked_by(cut.V, cut.F, out[y].V, out[y].F, directions[x], diag).blocked
            free_y = not blocked_by(out[y].V, out[y].F, cut.V, cut.F, directions[y], diag).blocked
            rank = 2 * (free_x and free_y) + (free_x or free_y)
            if rank > best_rank:
                best, best_rank = (x, y, cut), rank
        if best is not None:
            x, y, cut = best
            trial = out[:x] + [cut] + out[x + 1:]
            if accept is None or accept(trial):
                out = trial
                carved.append({"piece": x, "by": y, "volume": float(o["volume"])})
    return Carving(out, carved)
