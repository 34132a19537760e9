"""Fewer mold pieces where the verdict on the outputs agrees (issue 18; Sec.
5.1-5.2 charge a label once however many pieces it falls into).

The labeling's hard seam terms (C2 marks, the shell constraint Eq. 4) are
measured on the input, before the deformation, and with walls along the
surface normal, so they forbid merges that the outputs allow: the
deformation turns marked faces into a height field and the contact walls'
own directions let the pieces slide apart. The shell constraint also
leaves pieces of one or two triangles as buffers between two neighbours,
needles a caster cannot make or handle. So, after the removal rounds:

1. every piece smaller than ``(SMALL_PIECE_SIDE * diagonal) ** 2`` joins the
   neighbour sharing its longest boundary whose label holds all its faces,
   all in one trial;
2. then, one merge per trial within a budget, a piece joins a neighbour's
   label that holds all its faces, or two neighbouring pieces take together
   a third label that holds both (a direction between theirs);
   :func:`merge_candidates` orders them.

Each trial is deformed, built and certified from its outputs
(:mod:`mold.certify`) and kept only when it fails no check more often than
the result so far and stays manufacturable if that was (:func:`no_worse`).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, replace

import numpy as np

from mold.assembly import Assembly
from mold.certify import Verdict, check_deviation, check_height_fields, check_shell
from pipeline.inputs import Inputs
from pipeline.meshio import CleanMesh
from pipeline.options import StageOptions
from pipeline.params import JobParams
from pipeline.stages import DeformationStage, Progress, SegmentationStage, run_certify, run_deformation, run_pieces
from segment.energy import SegmentationProblem
from segment.facesets import FaceSets
from segment.geometry import FaceGraph, face_normals_areas
from segment.segments import segmentation_of

#: A piece whose cavity area is below ``(SMALL_PIECE_SIDE * diagonal) ** 2`` is too
#: small to make (2% of the bounding-box diagonal: 2.3 mm on a 100 mm part).
SMALL_PIECE_SIDE = 0.02


@dataclass(frozen=True)
class SmallPieces:
    """The small pieces of a segmentation and where each would go.

    Attributes
    ----------
    segments : (k,) int64
        Small segments, smallest first.
    areas : (k,) float64
        Their areas, input units squared.
    targets : (k,) int64
        Label each would take (-1: no neighbour's label holds all its faces).
    """

    segments: np.ndarray
    areas: np.ndarray
    targets: np.ndarray

    def relabeled(self, labels: np.ndarray, segment_of_face: np.ndarray) -> np.ndarray:
        """(m,) int64: ``labels`` with every small segment that has a target moved to it."""
        out = labels.copy()
        for s, t in zip(self.segments, self.targets, strict=True):
            if t >= 0:
                out[segment_of_face == s] = t
        return out


def _seam_pairs(g: FaceGraph, segment_of_face: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The segments on the two sides of every seam edge, (k,) int64 twice."""
    a, b = segment_of_face[g.dual_i], segment_of_face[g.dual_j]
    seam = a != b
    return a[seam], b[seam]


def small_pieces(V: np.ndarray, F: np.ndarray, g: FaceGraph, problem: SegmentationProblem,
                 segment_of_face: np.ndarray, seg_label: np.ndarray, side: float = SMALL_PIECE_SIDE) -> SmallPieces:
    """Segments smaller than ``(side * diagonal) ** 2`` and the label each could join.

    Parameters
    ----------
    V : (n, 3) float64
        Input vertices (any units; the threshold is relative to their diagonal).
    F : (m, 3) int64
    g : FaceGraph
        Dual graph of ``F``.
    problem : SegmentationProblem
        The labeling problem over ``F`` (its face sets say which label holds a face).
    segment_of_face : (m,) int64
    seg_label : (S,) int64
        Label of each segment.
    side : float
        Fraction of the bounding-box diagonal.

    Returns
    -------
    SmallPieces
    """
    _, A = face_normals_areas(V, F)
    S = len(seg_label)
    area = np.bincount(segment_of_face, weights=A, minlength=S)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    small = np.flatnonzero(area < (side * diag) ** 2)
    small = small[np.argsort(area[small], kind="stable")]
    a, b = _seam_pairs(g, segment_of_face)
    targets = np.full(len(small), -1, dtype=np.int64)
    for k, s in enumerate(small):
        nb = np.r_[b[a == s], a[b == s]]
        faces = np.flatnonzero(segment_of_face == s)
        shared = np.bincount(nb, minlength=S)
        for o in np.argsort(-shared, kind="stable"):
            if shared[o] == 0:
                break
            if area[o] >= (side * diag) ** 2 and problem.lookup(faces, np.full(len(faces), seg_label[o]))[0].all():
                targets[k] = seg_label[o]
                break
    return SmallPieces(small.astype(np.int64), area[small], targets)


#: Single merges tried after the small pieces, at most (each deforms the
#: segments it changes, and builds and certifies the result where the cast
#: passes) ...
MAX_MERGE_TRIALS = 40
#: ... at most this many faces over all of them (a 69k-face bunny: 34 trials) ...
MERGE_FACE_BUDGET = 2_400_000
#: ... and no more once this many trials in a row were refused.
MERGE_PATIENCE = 8


@dataclass
class _Result:
    """One candidate result, built and certified."""

    segs: SegmentationStage
    dfm: DeformationStage
    asm: Assembly
    verdict: Verdict


def failure_tally(verdict: Verdict) -> Counter[str]:
    """How often each kind of check fails: its reasons (one per segment, piece
    or pair of pieces), and for the shell constraint the pairs of pieces
    whose seam violates it somewhere (as the removal rounds count failures)."""
    tally = Counter(r.check for r in verdict.reasons)
    for r in verdict.reasons:
        if r.check == "shell":
            tally["shell"] += max(len(r.where.get("segment_pairs", ())), 1) - 1
    return tally


def no_worse(before: Verdict, after: Verdict) -> bool:
    """Whether ``after`` fails no check more often than ``before`` (per kind of
    check, :func:`failure_tally`) and is manufacturable if ``before`` is."""
    if before.manufacturable and not after.manufacturable:
        return False
    b, a = failure_tally(before), failure_tally(after)
    return all(a[k] <= b[k] for k in a)


@dataclass(frozen=True)
class Merge:
    """A candidate merge: ``segments`` all take ``label``.

    Attributes
    ----------
    segments : tuple of int
        One segment joining a neighbour's label, or two neighbouring segments
        taking a third label together (a direction between theirs).
    label : int
    """

    segments: tuple[int, ...]
    label: int


#: Labels tried per pair of neighbouring segments, the fewest marked faces first.
PAIR_LABELS = 3
#: Memberships per pass of :func:`holding` (bounds its temporaries to ~16 MB each).
HOLDING_CHUNK = 2_000_000


def holding(problem: SegmentationProblem, segment_of_face: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Which labels' face sets hold every face of each segment, and how many of
    its faces each marks, in one pass over the problem's memberships.

    Parameters
    ----------
    problem : SegmentationProblem
    segment_of_face : (m,) int64
    n : int
        Segments.

    Returns
    -------
    full : (n, L) bool
        Label l's face set holds all of segment s's faces.
    marked : (n, L) int64
        Faces of segment s flipped or occluded in label l (where a member).
    """
    L, fp = problem.L, problem.face_indptr
    count = np.zeros(n * L, dtype=np.int64)
    marked = np.zeros(n * L, dtype=np.int64)
    cuts = np.unique(np.searchsorted(fp, np.arange(0, fp[-1], HOLDING_CHUNK)).clip(0, len(fp) - 1))
    for lo, hi in zip(cuts, np.r_[cuts[1:], len(fp) - 1], strict=True):  # faces, ~HOLDING_CHUNK memberships each
        if hi <= lo:
            continue
        key = np.repeat(segment_of_face[lo:hi] * L, np.diff(fp[lo:hi + 1])) + problem.face_labels[fp[lo]:fp[hi]]
        count += np.bincount(key, minlength=n * L)
        marked += np.bincount(key[problem.face_label_marked[fp[lo]:fp[hi]]], minlength=n * L)
    return count.reshape(n, L) == np.bincount(segment_of_face, minlength=n)[:, None], marked.reshape(n, L)


def _groups(keys: np.ndarray, n: int) -> list[np.ndarray]:
    """The positions of each key 0..n-1 in ``keys``, increasing."""
    order = np.argsort(keys, kind="stable")
    return np.split(order, np.cumsum(np.bincount(keys, minlength=n))[:-1])


def merge_candidates(problem: SegmentationProblem, g: FaceGraph, labels: np.ndarray, segment_of_face: np.ndarray,
                     seg_label: np.ndarray, pair_labels: int = PAIR_LABELS) -> list[Merge]:
    """Every merge whose label holds all the faces it moves: a segment into a
    neighbouring segment's label, and two neighbouring segments into one of
    the ``pair_labels`` labels that mark fewest of their faces. Ordered by the
    fewest hard terms the move adds (the energy's count on the input), then the
    fewest marked faces, then the most seam edges (dual edges) it removes.

    Returns
    -------
    list of Merge
    """
    S = len(seg_label)
    a, b = _seam_pairs(g, segment_of_face)
    # a move changes only the dual edges at the faces it moves (their labels all hold them)
    ends = np.r_[segment_of_face[g.dual_i], segment_of_face[g.dual_j]]
    edges_of = [np.unique(e % len(g.dual_i)) for e in _groups(ends, S)]
    full, marked = holding(problem, segment_of_face, S)
    moves: list[tuple[tuple[int, ...], int, int]] = []  # (segments, label, marked)
    for s in range(S):
        near = np.unique(seg_label[np.r_[b[a == s], a[b == s]]])
        moves += [((s,), int(lab), int(marked[s, lab])) for lab in near[full[s, near]]]
    for s, u in np.unique(np.sort(np.c_[a, b], axis=1), axis=0):
        both = full[s] & full[u]
        both[seg_label[[s, u]]] = False  # a label of s or u: a single move already
        held = np.flatnonzero(both)
        k = marked[s, held] + marked[u, held]
        order = np.argsort(k, kind="stable")[:pair_labels]
        moves += [((int(s), int(u)), int(lab), int(c)) for lab, c in zip(held[order], k[order], strict=True)]
    ranked = []
    for segs, lab, k in moves:
        e = np.unique(np.concatenate([edges_of[s] for s in segs]))
        la, lb = labels[g.dual_i[e]], labels[g.dual_j[e]]
        ta, tb = la.copy(), lb.copy()
        ta[np.isin(segment_of_face[g.dual_i[e]], segs)] = lab
        tb[np.isin(segment_of_face[g.dual_j[e]], segs)] = lab
        added = int(problem.pairwise_hard(e, ta, tb).sum()) - int(problem.pairwise_hard(e, la, lb).sum())
        removed = int((la != lb).sum()) - int((ta != tb).sum())
        ranked.append((added, k, -removed, segs, lab))
    ranked.sort()
    return [Merge(r[3], r[4]) for r in ranked]


def merge_pieces(mesh: CleanMesh, fs: FaceSets, segs: SegmentationStage, dfm: DeformationStage,
                 asm: Assembly, opts: StageOptions, inputs: Inputs, params: JobParams,
                 progress: Progress, memo: dict | None = None,
                 ) -> tuple[SegmentationStage, DeformationStage, Assembly, dict]:
    """Fewer pieces where the verdict on the outputs agrees (module docstring).

    First every small piece joins its neighbour, all in one trial; then one
    merge per trial (a piece into a neighbour's label, or two neighbours into
    a third label), in the order of :func:`merge_candidates`, each kept when
    :func:`no_worse` than the result
    so far (at most :data:`MAX_MERGE_TRIALS` trials and
    :data:`MERGE_FACE_BUDGET` faces over them, and none after
    :data:`MERGE_PATIENCE` refusals in a row).

    ``fs`` are the face sets before any round took memberships out; the
    returned dict is ``report.json``'s ``piece_merges`` (pieces numbered as
    they were when each trial started). ``memo``: the segments deformed so
    far (:func:`deform.deformation.deform_segments`); a trial changes a few.
    """
    sg = segs.segmentation
    problem = _problem(mesh, fs, segs, opts, inputs, params)
    memo = {} if memo is None else memo
    cur = _Result(segs, dfm, asm, run_certify(mesh, sg, dfm, asm, None, opts, inputs.max_deviation))
    sp = small_pieces(mesh.V, mesh.F, segs.graph, problem, sg.segment_of_face, sg.seg_label)
    budget = min(MAX_MERGE_TRIALS, MERGE_FACE_BUDGET // max(len(mesh.F), 1))
    rep: dict = {"small_side_fraction": SMALL_PIECE_SIDE, "small": [
        {"piece": int(s), "area": float(a), "joins_label": int(t) if t >= 0 else None}
        for s, a, t in zip(sp.segments, sp.areas, sp.targets, strict=True)],
        "pieces_before": sg.n_segments, "trial_budget": budget, "trials": []}
    if (sp.targets >= 0).any():
        cur = _try(cur, sp.relabeled(sg.labels, sg.segment_of_face), [int(x) for x in sp.segments[sp.targets >= 0]],
                   -1, mesh, problem, opts, inputs, params, progress, rep, memo)
    refused: set[tuple[tuple[int, ...], int]] = set()  # (first face of each segment, label)
    tries: Counter[tuple[int, ...]] = Counter()  # refusals per set of segments: try other pieces first
    refusals = 0  # in a row
    for _ in range(budget):
        if refusals == MERGE_PATIENCE:
            rep["stopped"] = f"{MERGE_PATIENCE} trials in a row refused"
            break
        sg = cur.segs.segmentation
        first = np.full(sg.n_segments, len(mesh.F))
        np.minimum.at(first, sg.segment_of_face, np.arange(len(mesh.F)))
        todo = [m for m in merge_candidates(problem, cur.segs.graph, sg.labels, sg.segment_of_face, sg.seg_label)
                if _key(m, first) not in refused]
        if not todo:
            break
        m = min(todo, key=lambda m: tries[_key(m, first)[0]])  # the first of the least refused
        labels = sg.labels.copy()
        labels[np.isin(sg.segment_of_face, m.segments)] = m.label
        before = cur
        cur = _try(cur, labels, list(m.segments), m.label, mesh, problem, opts, inputs, params, progress, rep,
                   memo)
        refusals = refusals + 1 if cur is before else 0
        if cur is before:
            refused.add(_key(m, first))
            tries[_key(m, first)[0]] += 1
    rep["pieces_after"] = cur.segs.segmentation.n_segments
    rep["merged"] = rep["pieces_before"] - rep["pieces_after"]
    return cur.segs, cur.dfm, cur.asm, rep


def _key(m: Merge, first: np.ndarray) -> tuple[tuple[int, ...], int]:
    """A merge named by the first face of each segment (segment numbers change between trials)."""
    return tuple(sorted(int(first[s]) for s in m.segments)), m.label


def _problem(mesh: CleanMesh, fs: FaceSets, segs: SegmentationStage, opts: StageOptions, inputs: Inputs,
             params: JobParams) -> SegmentationProblem:
    """The labeling problem the segmentation was made under (the face sets before the rounds)."""
    ew = None
    if segs.accessibility is not None:  # hidden seams: the same edge weights as the labeling
        acc, g = segs.accessibility, segs.graph
        ew = (0.5 * (acc[g.dual_i] + acc[g.dual_j])) ** params.hidden_power
    return SegmentationProblem(mesh.V_unit, mesh.F, segs.graph, fs, opts.energy, no_seam=inputs.no_seam,
                               edge_weight=ew)


def _try(cur: _Result, labels: np.ndarray, pieces: list[int], label: int, mesh: CleanMesh,
         problem: SegmentationProblem, opts: StageOptions, inputs: Inputs, params: JobParams, progress: Progress,
         rep: dict, memo: dict | None = None) -> _Result:
    """Deform, build and certify ``labels``; the new result where it is no worse, else ``cur``
    (``memo``: the segments deformed so far, :func:`deform.deformation.deform_segments`)."""
    k = len(rep["trials"]) + 1

    def p(stage: str, fraction: float, message: str) -> None:  # the removal rounds' stage is done
        progress("repair", 1.0, f"merge {k}: {stage} {message}".rstrip())
    sg = cur.segs.segmentation
    seg2 = segmentation_of(mesh.V_unit, mesh.F, problem, cur.segs.graph, labels, sg.expansion, dict(sg.timings_s),
                           sg.merged_fragments)
    dfm2 = run_deformation(mesh, seg2, opts, inputs, p, memo)
    if dfm2.tilts is not None and dfm2.tilts.tilted:  # the pieces are pulled along the tilted directions
        seg2 = replace(seg2, segment_directions=dfm2.tilts.directions)
    verdict = _surface_verdict(dfm2, seg2.segment_directions, inputs.max_deviation)
    kept = no_worse(cur.verdict, verdict)  # the cast's own checks first: they cost no pieces
    if kept:
        asm2 = run_pieces(mesh, seg2, dfm2, opts, params.wall_thickness, params.contact_width, p)
        verdict = run_certify(mesh, seg2, dfm2, asm2, None, opts, inputs.max_deviation)
        kept = no_worse(cur.verdict, verdict)
    rep["trials"].append({"pieces": pieces, "label": None if label < 0 else label, "kept": kept,
                          "failed_checks": dict(failure_tally(verdict))})
    return _Result(replace(cur.segs, segmentation=seg2), dfm2, asm2, verdict) if kept else cur


def _surface_verdict(dfm: DeformationStage, directions: np.ndarray, max_deviation: float) -> Verdict:
    """The checks of the cast alone (C1, C2, the shell constraint, the deviation):
    part of :func:`mold.certify.certify`, without the pieces."""
    reasons = check_height_fields(dfm.V, dfm.F, dfm.deformation.segment_of_face, directions)[0]
    reasons += check_shell(dfm.V, dfm.F, dfm.deformation.segment_of_face, directions)[0]
    reasons += check_deviation(dfm.deviation, max_deviation)[0]
    return Verdict(not reasons, reasons, {})
