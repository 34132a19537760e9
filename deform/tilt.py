"""Small tilts of a segment's direction after deformation (Sec. 6.4, 6.5).

Constrained ARAP and residual remeshing leave some segments with a few faces
just past vertical (d . n slightly below 0: walls seen edge-on). The
direction was sampled (Sec. 4.3), not derived: any direction within a few
degrees that every face of the segment faces is as good. For each segment
that fails C1, a linear program finds the tilt within a limit that
maximises the smallest d . n, for growing limits up to ``max_angle``; the
first tilt is kept where every face then faces it, C2 gets no worse, and no
more seams of the segment break the shell constraint than before.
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


def _shell_failures(seg, D, s, g, ti, tj, ev) -> int:
    """Seam edges of segment s where the shell constraint fails."""
    mine = (seg[g.dual_i] == s) ^ (seg[g.dual_j] == s)
    i, j = g.dual_i[mine], g.dual_j[mine]
    return int(wall_shell_fails(D[seg[i]], D[seg[j]], ti[mine], tj[mine], ev[mine], 1e-9).sum())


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
    return Tilts(D, tilted)

