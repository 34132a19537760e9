"""Small tilts of a segment's direction after deformation (Sec. 6.4, 6.5).

Constrained ARAP and residual remeshing leave some segments with a few faces
just past vertical (d . n slightly below 0: walls seen edge-on). The
direction was sampled (Sec. 4.3), not derived: any direction within a few
degrees that every face of the segment faces is as good. For each segment
that fails C1, a linear program finds the tilt within a limit that
maximises the smallest d . n, for growing limits up to ``max_angle``; the
first tilt is kept where every face then faces it, C2 gets no worse, and no
more seams of the segment break the shell constraint than before. Then every
segment with seam edges that break the shell constraint may tilt too, where
that leaves fewer of them and keeps C1 and C2 (:func:`_shell_tilt`): a
direction a few degrees off often meets Eq. 4 across the seam as well.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from segment.energy import outward_tangent, wall_shell_fails
from segment.geometry import face_graph, face_normals_areas, projection_frame, winding_edge_vectors
from segment.occlusion import overlapped_faces

#: Tilt limits tried in turn, as fractions of ``max_angle_deg``.
TILT_STEPS = (0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0)


@dataclass(frozen=True)
class Tilts:
    """Directions after tilting.

    Attributes
    ----------
    directions : (S, 3) float64
        Unit direction of each segment (unchanged where no tilt was kept).
    tilted : list of dict
        Per kept tilt: ``segment``, ``degrees``, ``min_dot_before``, ``min_dot_after``.
    """

    directions: np.ndarray
    tilted: list


def _best_tilt(N: np.ndarray, d: np.ndarray, max_angle: float) -> np.ndarray | None:
    """The unit direction within ``max_angle`` (radians) of d maximising min(N @ d')."""
    R = projection_frame(d)
    u, v = R[0], R[1]
    r = np.tan(max_angle) / np.sqrt(2.0)
    # a tilt changes N.d by at most sqrt(2) r, so the optimum is at most min(N.d) + sqrt(2) r and
    # faces above min(N.d) + 2 sqrt(2) r cannot bind: the LP without them has the same optimum
    c = N @ d
    N = N[c <= c.min() + 2.0 * np.sqrt(2.0) * r + 1e-12]
    # maximise t subject to N.d + a N.u + b N.v >= t
    A = np.column_stack([-(N @ u), -(N @ v), np.ones(len(N))])
    res = linprog(np.array([0.0, 0.0, -1.0]), A_ub=A, b_ub=N @ d, bounds=[(-r, r), (-r, r), (None, None)],
                  method="highs")
    if not res.success:
        return None
    a, b, _ = res.x
    w = d + a * u + b * v
    return w / np.linalg.norm(w)


def _seam_tilt(T: np.ndarray, N: np.ndarray, floor: float, d: np.ndarray, max_angle: float) -> np.ndarray | None:
    """The unit direction within ``max_angle`` (radians) of d maximising
    min(T @ d') while every N @ d' stays at least ``floor``; None if infeasible."""
    R = projection_frame(d)
    u, v = R[0], R[1]
    r = np.tan(max_angle) / np.sqrt(2.0)
    c = N @ d
    N = N[c <= floor + 2.0 * np.sqrt(2.0) * r + 1e-12]  # the others stay above floor
    A = np.r_[np.column_stack([-(T @ u), -(T @ v), np.ones(len(T))]),
              np.column_stack([-(N @ u), -(N @ v), np.zeros(len(N))])]
    b = np.r_[T @ d, N @ d - floor]
    res = linprog(np.array([0.0, 0.0, -1.0]), A_ub=A, b_ub=b, bounds=[(-r, r), (-r, r), (None, None)],
                  method="highs")
    if not res.success:
        return None
    w = d + res.x[0] * u + res.x[1] * v
    return w / np.linalg.norm(w)


def _shell_failing(seg, D, s, g, ti, tj, ev) -> tuple[np.ndarray, np.ndarray]:
    """Segment s's seam edges where the shell constraint fails: (k,) int64 dual
    edges, and (k, 3) the outward tangents of the faces across them (Eq. 4
    asks d_s . t >= 0 of each)."""
    mine = np.flatnonzero((seg[g.dual_i] == s) ^ (seg[g.dual_j] == s))
    i, j = g.dual_i[mine], g.dual_j[mine]
    bad = wall_shell_fails(D[seg[i]], D[seg[j]], ti[mine], tj[mine], ev[mine], 1e-9)
    across = np.where((seg[i] == s)[:, None], tj[mine], ti[mine])
    return mine[bad], across[bad]


def _shell_failures(seg, D, s, g, ti, tj, ev) -> int:
    """Seam edges of segment s where the shell constraint fails."""
    return len(_shell_failing(seg, D, s, g, ti, tj, ev)[0])


def tilt_directions(V: np.ndarray, F: np.ndarray, segment_of_face: np.ndarray, directions: np.ndarray,
                    max_angle_deg: float = 10.0) -> Tilts:
    """Tilt the direction of every segment that fails C1 (see the module docstring).

    Parameters
    ----------
    V : (n, 3) float64
        Deformed surface.
    F : (m, 3) int64
    segment_of_face : (m,) int64
    directions : (S, 3) float64
        Unit direction per segment.
    max_angle_deg : float
        Largest tilt, degrees.

    Returns
    -------
    Tilts
    """
    N, A = face_normals_areas(V, F)
    D = np.array(directions, dtype=np.float64, copy=True)
    g = face_graph(F)
    E = g.edges[g.dual_edge]
    ev = winding_edge_vectors(V, F, g.dual_i, E)
    ti, tj = outward_tangent(V, F, N, g.dual_i, E), outward_tangent(V, F, N, g.dual_j, E)
    tilted = []
    for s in range(len(D)):
        faces = np.flatnonzero((segment_of_face == s) & (A > 0))
        Ns = N[faces]
        before = float((Ns @ D[s]).min()) if len(faces) else 0.0
        if before >= 0.0:
            continue
        Fs = F[faces]
        over = overlapped_faces(V, Fs, D[s]).sum()
        shell = _shell_failures(segment_of_face, D, s, g, ti, tj, ev)
        w = None
        for frac in TILT_STEPS:  # the smallest tilt that works: larger ones turn the seams more
            c = _best_tilt(Ns, D[s], np.deg2rad(frac * max_angle_deg))
            if c is None or (Ns @ c).min() <= 0.0 or overlapped_faces(V, Fs, c).sum() > over:
                continue
            trial = D.copy()
            trial[s] = c
            if _shell_failures(segment_of_face, trial, s, g, ti, tj, ev) <= shell:
                w = c
                break
        if w is None:
            continue
        tilted.append({"segment": s, "degrees": float(np.degrees(np.arccos(np.clip(w @ D[s], -1, 1)))),
                       "min_dot_before": before, "min_dot_after": float((Ns @ w).min())})
        D[s] = w
    for s in range(len(D)):  # then the seams: each side may turn to meet Eq. 4 there
        w = _shell_tilt(V, F, N, A, segment_of_face, D, s, g, ti, tj, ev, np.deg2rad(max_angle_deg))
        if w is not None:
            Ns = N[(segment_of_face == s) & (A > 0)]
            tilted.append({"segment": s, "degrees": float(np.degrees(np.arccos(np.clip(w @ D[s], -1, 1)))),
                           "min_dot_before": float((Ns @ D[s]).min()), "min_dot_after": float((Ns @ w).min()),
                           "shell_edges_before": _shell_failures(segment_of_face, D, s, g, ti, tj, ev)})
            D[s] = w
            tilted[-1]["shell_edges_after"] = _shell_failures(segment_of_face, D, s, g, ti, tj, ev)
    return Tilts(D, tilted)


def _shell_tilt(V, F, N, A, seg, D, s, g, ti, tj, ev, max_angle: float) -> np.ndarray | None:
    """The smallest tilt of segment s's direction (growing limits up to
    ``max_angle``, radians) after which fewer of its seam edges break the
    shell constraint, every face that faced it still does and C2 gets no
    worse; None if there is none. The program maximises the smallest d . t
    over the tangents across its failing edges (Eq. 4's half that s's
    direction decides) and keeps every d . n of its faces above the smallest
    now (or 1e-3)."""
    bad, T = _shell_failing(seg, D, s, g, ti, tj, ev)
    if not len(bad):
        return None
    faces = np.flatnonzero((seg == s) & (A > 0))
    Ns, Fs = N[faces], F[faces]
    faced = bool((Ns @ D[s]).min() > 0.0)
    over = None
    floor = min(float((Ns @ D[s]).min()), 1e-3)  # no face turns further from facing it
    for frac in TILT_STEPS:
        c = _seam_tilt(T, Ns, floor, D[s], frac * max_angle)
        if c is None or (faced and (Ns @ c).min() <= 0.0):
            continue
        trial = D.copy()
        trial[s] = c
        if _shell_failures(seg, trial, s, g, ti, tj, ev) >= len(bad):
            continue
        over = overlapped_faces(V, Fs, D[s]).sum() if over is None else over
        if overlapped_faces(V, Fs, c).sum() <= over:
            return c
    return None

