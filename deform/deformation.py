"""Deform every segment into a height field (Herholz et al. 2015, Sec. 6, 6.4).

Each segment is solved independently with its boundary vertices fixed (this
keeps C2/C3 of the seams and decouples the segments): constrained ARAP, then
residual remeshing where faces are still flipped, then the independent
height-field check of :mod:`deform.validate`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from deform.arap import ArapOptions, ArapSolver
from deform.remesh import remesh_violations
from deform.validate import check_height_field
from segment.geometry import face_graph, face_normals_areas


@dataclass
class SegmentDeformation:
    """Per-segment numbers for the report (lengths as fractions of the bbox diagonal)."""

    id: int
    flipped_before: int
    flipped_after_deformation: int
    flipped_after_remeshing: int
    overlapping_after: int
    max_displacement: float
    mean_displacement: float
    arap_residual: float
    arap_iterations: int
    holes_remeshed: int
    failed_regions: int
    height_field: bool


@dataclass
class Deformation:
    """Deformed mesh and per-segment report.

    Attributes
    ----------
    V : (n, 3) float64
        Deformed vertices (same indexing as the input; vertices dropped by
        remeshing are unreferenced here and removed on export).
    F : (k, 3) int64
        Faces after remeshing.
    segment_of_face : (k,) int64
    segments : list of SegmentDeformation
    """

    V: np.ndarray
    F: np.ndarray
    segment_of_face: np.ndarray
    segments: list = field(default_factory=list)

    @property
    def failing_segments(self) -> list[int]:
        return [s.id for s in self.segments if not s.height_field]


def deform_segments(
    V: np.ndarray,
    F: np.ndarray,
    segment_of_face: np.ndarray,
    directions: np.ndarray,
    options: ArapOptions = ArapOptions(),
    fixed_faces: np.ndarray | None = None,
    progress: Callable[[str, float, str], None] | None = None,
    max_fill_distance: float | None = None,
) -> Deformation:
    """Constrained ARAP + remeshing per segment.

    Parameters
    ----------
    V : (n, 3) float64
        Unit-cube vertices.
    F : (m, 3) int64
    segment_of_face : (m,) int64
    directions : (S, 3) float64
        Unit direction per segment.
    options : ArapOptions
    fixed_faces : (m,) bool, optional
        Faces not to be deformed: their vertices stay fixed.
    max_fill_distance : float, optional
        Residual remeshing fills a hole only when the fill stays this close
        to the input faces it replaces (unit-cube units; see
        :func:`deform.remesh.remesh_violations`). Default: no limit.
    progress : callable, optional

    Returns
    -------
    Deformation
    """
    S = len(directions)
    g = face_graph(F)
    # segment boundary vertices: on a seam or on the mesh boundary
    seam = np.zeros(len(g.edges), dtype=bool)
    seam[g.dual_edge[segment_of_face[g.dual_i] != segment_of_face[g.dual_j]]] = True
    seam |= ~g.interior
    fixed = np.zeros(len(V), dtype=bool)
    fixed[g.edges[seam].ravel()] = True
    if fixed_faces is not None:
        fixed[F[fixed_faces].ravel()] = True
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    Vd = V.copy()
    out_F, out_seg, reports = [], [], []
    for s in range(S):
        fs = np.flatnonzero(segment_of_face == s)
        Fs = F[fs]
        d = directions[s]
        N, _ = face_normals_areas(V, Fs)
        before = int((N @ d < 0).sum())
        verts = np.unique(Fs)
        local = np.full(len(V), -1, dtype=np.int64)
        local[verts] = np.arange(len(verts))
        Fl = local[Fs]
        Vl = V[verts]
        if before > 0 and options.max_iter > 0:
            solver = ArapSolver(Vl, Fl, fixed[verts])
            res = solver.solve(direction=d, options=options)
            Vl2, resid, iters = res.V, res.energy[-1] if res.energy else 0.0, res.iterations
        else:
            Vl2, resid, iters = Vl.copy(), 0.0, 0
        N2, _ = face_normals_areas(Vl2, Fl)
        after = int((N2 @ d < 0).sum())
        rm = remesh_violations(Vl2, Fl, d, rest=Vl, max_fill_distance=max_fill_distance)
        N3, _ = face_normals_areas(Vl2, rm.F)
        after_rm = int((N3 @ d < 0).sum())
        chk = check_height_field(Vl2, rm.F, d)
        disp = np.linalg.norm(Vl2 - Vl, axis=1) / diag
        Vd[verts] = Vl2
        out_F.append(verts[rm.F])
        out_seg.append(np.full(len(rm.F), s, dtype=np.int64))
        reports.append(
            SegmentDeformation(
                id=s,
                flipped_before=before,
                flipped_after_deformation=after,
                flipped_after_remeshing=after_rm,
                overlapping_after=chk.overlapping,
                max_displacement=float(disp.max()),
                mean_displacement=float(disp.mean()),
                arap_residual=float(resid),
                arap_iterations=int(iters),
                holes_remeshed=rm.holes,
                failed_regions=rm.failed_regions,
                height_field=chk.ok,
            )
        )
        if progress is not None:
            progress("deform", (s + 1) / S, f"segment {s + 1}/{S}")
    return Deformation(Vd, np.concatenate(out_F), np.concatenate(out_seg), reports)
