"""Separate molds for separate bodies (Sec. 8.1 applied per cast).

A mesh of several bodies (a set of chess pieces, a part and its lid) is
several casts. Each gets a mold of its own, made and opened on its own, so
pieces of different molds may occupy the same space and never block one
another. Bodies whose bounding boxes intersect (a ring through a ring, a
shell inside a shell) stay in one mold: they cannot be cast apart without
changing how they sit, and the checks treat them as one cast, as before.

Bodies are the edge-connected components of the cast surface; a segment
belongs to the mold of its faces.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mold.pieces import Solid, cavity_check, signed_volume, to_manifold
from segment.geometry import connected_components, face_graph

#: Bodies whose boxes come closer than this fraction of the whole mesh's
#: diagonal share a mold (boxes that only touch are treated as intersecting).
BOX_GAP = 1e-9


@dataclass(frozen=True)
class MoldGroups:
    """Which mold each face and segment belongs to.

    Attributes
    ----------
    face : (m,) int64
        Mold of each cast face, in [0, count).
    segment : (S,) int64
        Mold of each segment (the mold of its faces).
    bodies : (count,) int64
        Bodies (edge-connected components of the cast) in each mold.
    count : int
        Number of molds.
    """

    face: np.ndarray
    segment: np.ndarray
    bodies: np.ndarray
    count: int

    def faces_of(self, g: int) -> np.ndarray:
        """(k,) int64: indices of the cast faces in mold ``g``."""
        return np.flatnonzero(self.face == g)

    def pieces_of(self, g: int) -> np.ndarray:
        """(k,) int64: indices of the segments (pieces) in mold ``g``."""
        return np.flatnonzero(self.segment == g)


def _box_components(lo: np.ndarray, hi: np.ndarray, gap: float) -> tuple[int, np.ndarray]:
    """Components of the graph joining boxes that intersect (up to ``gap``),
    by a sweep over boxes sorted by their low x."""
    c = len(lo)
    order = np.argsort(lo[:, 0], kind="stable")
    end = np.searchsorted(lo[order, 0], hi[order, 0] + gap, side="right")  # boxes starting before each ends
    ii: list[np.ndarray] = []
    jj: list[np.ndarray] = []
    for r, a in enumerate(order):
        rest = order[r + 1:end[r]]
        if len(rest):
            hit = rest[((lo[rest] <= hi[a] + gap) & (lo[a] <= hi[rest] + gap)).all(1)]
            ii.append(np.full(len(hit), a))
            jj.append(hit)
    i = np.concatenate(ii) if ii else np.zeros(0, dtype=np.int64)
    j = np.concatenate(jj) if jj else np.zeros(0, dtype=np.int64)
    return connected_components(c, i.astype(np.int64), j.astype(np.int64))


def mold_groups(V: np.ndarray, F: np.ndarray, segment_of_face: np.ndarray, n_segments: int) -> MoldGroups:
    """Split a cast into separate molds (see the module docstring).

    Parameters
    ----------
    V : (n, 3) float64
        Cast vertices.
    F : (m, 3) int64
        Cast faces.
    segment_of_face : (m,) int64
        Segment of each face, in [0, n_segments).
    n_segments : int

    Returns
    -------
    MoldGroups
    """
    g = face_graph(F)
    nb, body = connected_components(len(F), g.dual_i, g.dual_j)
    P = V[F].reshape(-1, 3)
    key = np.repeat(body, 3)
    lo = np.full((nb, 3), np.inf)
    hi = np.full((nb, 3), -np.inf)
    np.minimum.at(lo, key, P)
    np.maximum.at(hi, key, P)
    diag = float(np.linalg.norm(V.max(0) - V.min(0))) if len(V) else 0.0
    count, mold_of_body = _box_components(lo, hi, BOX_GAP * diag)
    face = mold_of_body[body].astype(np.int64)
    segment = np.zeros(n_segments, dtype=np.int64)
    segment[segment_of_face] = face  # a segment is face-connected: one body, one mold
    return MoldGroups(face, segment, np.bincount(mold_of_body, minlength=count).astype(np.int64), int(count))


def one_mold(n_faces: int, n_pieces: int, bodies: int = 1) -> MoldGroups:
    """Every face and piece in one mold (pieces not made from the cast's own faces)."""
    return MoldGroups(np.zeros(n_faces, dtype=np.int64), np.zeros(n_pieces, dtype=np.int64),
                      np.array([bodies], dtype=np.int64), 1)


def mold_casts(V: np.ndarray, F: np.ndarray, groups: MoldGroups) -> list[Solid]:
    """The cast of each mold: its faces, with only the vertices they use."""
    out = []
    for g in range(groups.count):
        Fg = F[groups.faces_of(g)]
        used, inv = np.unique(Fg, return_inverse=True)
        out.append(Solid(V[used], inv.reshape(-1, 3).astype(np.int64)))
    return out


def open_casts(casts: list[Solid]) -> list[int]:
    """Molds whose cast is not a closed manifold (manifold3d refuses it): the
    input was closed but the deformation or remeshing left it open or pinched."""
    import manifold3d as m3d

    out = []
    for g, c in enumerate(casts):
        try:
            ok = len(c.F) > 0 and to_manifold(c).status() == m3d.Error.NoError
        except (m3d.ManifoldError, ValueError):
            ok = False
        if not ok:
            out.append(g)
    return out


def cast_overlaps(man: list, casts: list[Solid], groups: MoldGroups) -> list[float]:
    """(k,) overlap volume of each piece (manifold3d Manifold) with its own mold's cast."""
    cm = [to_manifold(c) for c in casts]
    # manifold3d's rounding can give -1e-20 for none
    return [max(0.0, float((m ^ cm[groups.segment[s]]).volume())) for s, m in enumerate(man)]


def cavity_by_mold(man: list, casts: list[Solid], groups: MoldGroups,
                   plugs: list[tuple[int, Solid]] | None = None) -> dict:
    """:func:`mold.pieces.cavity_check` of every mold with its own cast
    (``plugs``: (mold, solid) pairs united with that mold's pieces first, such
    as the channels cut into them).

    Returns
    -------
    dict
        ``cavity_volume``, ``cast_volume`` and ``trapped_gap_volume`` summed
        over the molds, ``trapped_gaps`` counted, ``relative_difference`` the
        worst mold's (None when a mold's cast is empty), ``worst_mold`` its
        index and ``molds`` each mold's own check.
    """
    per: list[dict[str, Any]] = []
    for g in range(groups.count):
        pieces = [man[s] for s in groups.pieces_of(g)]
        pieces += [to_manifold(p, precise=True) for k, p in (plugs or []) if k == g and len(p.F)]
        c = casts[g]
        per.append(cavity_check(pieces, signed_volume(c.V, c.F), bodies=int(groups.bodies[g])) if pieces else
                   {"cavity_volume": 0.0, "cast_volume": signed_volume(c.V, c.F), "relative_difference": None,
                    "trapped_gaps": 0, "trapped_gap_volume": 0.0})
    rel = [p["relative_difference"] for p in per]
    worst = int(np.argmax([np.inf if r is None else r for r in rel])) if per else 0
    return {
        "cavity_volume": float(sum(p["cavity_volume"] for p in per)),
        "cast_volume": float(sum(p["cast_volume"] for p in per)),
        "relative_difference": None if not per or rel[worst] is None else float(rel[worst]),
        "trapped_gaps": int(sum(p["trapped_gaps"] for p in per)),
        "trapped_gap_volume": float(sum(p["trapped_gap_volume"] for p in per)),
        "worst_mold": worst,
        "molds": per if len(per) > 1 else [],
    }
