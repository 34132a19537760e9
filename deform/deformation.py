"""Deform every segment into a height field (Herholz et al. 2015, Sec. 6, 6.4).

Each segment is solved independently with its boundary vertices fixed (this
keeps C2/C3 of the seams and decouples the segments): constrained ARAP, then
residual remeshing where faces are still flipped, then the independent
height-field check of :mod:`deform.validate`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from deform.arap import ArapOptions, ArapSolver
from deform.remesh import remesh_violations
from deform.validate import check_height_field
from segment.geometry import face_graph, face_normals_areas
from segment.parallel import fork_imap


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
    workers: int = 1,
    memo: dict | None = None,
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
    workers : int
        Segments deformed at a time, each in a forked process (largest
        first, :func:`segment.parallel.fork_imap`); the result does not
        depend on it.
    memo : dict, optional
        Segments deformed by earlier calls, filled in here: a segment with
        the same faces, direction and fixed vertices on the same mesh and
        options is taken from it, not solved again (trials that change a
        few segments of a labeling). Keep one per mesh: it holds every
        segment it has seen.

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

    def one(s: int) -> _Deformed:
        return _deform_segment(V, F, np.flatnonzero(segment_of_face == s), s, directions[s], fixed, options,
                               diag, max_fill_distance)

    sizes = np.bincount(segment_of_face, minlength=S)
    keys = _memo_keys(V, F, segment_of_face, directions, fixed, options, max_fill_distance) if memo is not None else []
    done: dict[int, _Deformed] = {}
    if memo is not None:
        done = {s: replace(memo[k], report=replace(memo[k].report, id=s)) for s, k in enumerate(keys) if k in memo}
    order = [int(s) for s in np.argsort(-sizes, kind="stable") if s not in done]  # largest first: workers end together
    for s, res in zip(order, fork_imap(one, order, workers), strict=True):
        done[s] = res
        if memo is not None:
            memo[keys[s]] = res
        if progress is not None:
            progress("deform", len(done) / S, f"segment {len(done)}/{S}")
    parts = [done[s] for s in range(S)]
    Vd = V.copy()
    for res in parts:  # shared (seam) vertices are fixed: every segment leaves them in place
        Vd[res.verts] = res.V
    return Deformation(Vd, np.concatenate([r.verts[r.F] for r in parts]).reshape(-1, 3),
                       np.concatenate([np.full(len(r.F), s, dtype=np.int64) for s, r in enumerate(parts)]),
                       [r.report for r in parts])


def _memo_keys(V: np.ndarray, F: np.ndarray, segment_of_face: np.ndarray, directions: np.ndarray,
               fixed: np.ndarray, options: ArapOptions, max_fill_distance: float | None) -> list[bytes]:
    """Per segment, a digest of what its deformation depends on: the mesh, the
    options, its faces, its direction and which of its vertices are fixed."""
    base = hashlib.blake2b(V.tobytes(), digest_size=16)
    base.update(F.tobytes())
    base.update(repr((options, max_fill_distance)).encode())
    order = np.argsort(segment_of_face, kind="stable")
    cuts = np.searchsorted(segment_of_face[order], np.arange(len(directions) + 1))
    keys = []
    for s in range(len(directions)):
        fs = order[cuts[s]:cuts[s + 1]]
        h = base.copy()
        h.update(fs.tobytes())
        h.update(np.ascontiguousarray(directions[s], dtype=np.float64).tobytes())
        h.update(np.packbits(fixed[np.unique(F[fs])]).tobytes())
        keys.append(h.digest())
    return keys


@dataclass
class _Deformed:
    """One segment deformed: its vertices (global ids and new positions), its faces after remeshing (local ids)."""

    verts: np.ndarray
    V: np.ndarray
    F: np.ndarray
    report: SegmentDeformation


def _deform_segment(V: np.ndarray, F: np.ndarray, fs: np.ndarray, s: int, d: np.ndarray, fixed: np.ndarray,
                    options: ArapOptions, diag: float, max_fill_distance: float | None) -> _Deformed:
    """Constrained ARAP, residual remeshing and the height-field check of segment ``s`` (faces ``fs``)."""
    Fs = F[fs]
    N, _ = face_normals_areas(V, Fs)
    before = int((N @ d < 0).sum())
    verts = np.unique(Fs)
    local = np.full(len(V), -1, dtype=np.int64)
    local[verts] = np.arange(len(verts))
    Fl = local[Fs]
    Vl = V[verts]
    if before > 0 and options.max_iter > 0:
        res = ArapSolver(Vl, Fl, fixed[verts]).solve(direction=d, options=options)
        Vl2, resid, iters = res.V, res.energy[-1] if res.energy else 0.0, res.iterations
    else:
        Vl2, resid, iters = Vl.copy(), 0.0, 0
    N2, _ = face_normals_areas(Vl2, Fl)
    after = int((N2 @ d < 0).sum())
    rm = remesh_violations(Vl2, Fl, d, rest=Vl, max_fill_distance=max_fill_distance)
    N3, _ = face_normals_areas(Vl2, rm.F)
    chk = check_height_field(Vl2, rm.F, d)
    disp = np.linalg.norm(Vl2 - Vl, axis=1) / diag
    report = SegmentDeformation(
        id=s,
        flipped_before=before,
        flipped_after_deformation=after,
        flipped_after_remeshing=int((N3 @ d < 0).sum()),
        overlapping_after=chk.overlapping,
        max_displacement=float(disp.max()),
        mean_displacement=float(disp.mean()),
        arap_residual=float(resid),
        arap_iterations=int(iters),
        holes_remeshed=rm.holes,
        failed_regions=rm.failed_regions,
        height_field=chk.ok,
    )
    return _Deformed(verts, Vl2, rm.F, report)
