"""The labeling of a mesh of several bodies, one body at a time (Sec. 5.2).

Face sets are connected (Sec. 4), so every label lies on one body, and the
energy (Eq. 6 plus label costs, the shell constraint, no-seam faces) is a
sum over bodies with nothing shared between them. Expansion on each body
alone reaches the same minima as on the whole mesh, at a fraction of the
work: a sweep over the whole mesh offers every body's labels to every
move's screening, so 50 bodies cost about 50 times as much per accepted
move. Each body keeps its best restart; the combined restart r (every body's
restart r) is reported as before, and the best labeling is at least as good
as every combined restart (lexicographically, per body and so in sum).
Small bodies are labelled together, in groups of :data:`GROUP_FACES` faces.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from segment.energy import EnergyOptions, SegmentationProblem
from segment.expansion import ExpansionOptions, ExpansionResult, RunResult, minimize
from segment.facesets import FaceSets
from segment.geometry import FaceGraph, connected_components, face_graph

#: Bodies are labelled in groups of at least this many faces (see :func:`mesh_bodies`).
GROUP_FACES = 2_000


@dataclass(frozen=True)
class Bodies:
    """Edge-connected bodies of a mesh (or groups of them) and the labels on each.

    Attributes
    ----------
    count : int
    body : (m,) int64
        Body (group) of each face.
    label_body : (L,) int64
        Body (group) of each label (-1 for an empty face set).
    """

    count: int
    body: np.ndarray
    label_body: np.ndarray


def mesh_bodies(g: FaceGraph, n_faces: int, fs: FaceSets, min_faces: int = 0) -> Bodies:
    """The bodies of a mesh (its dual graph's components) and of its labels.

    Bodies of fewer than ``min_faces`` faces are joined, in order, into
    groups of at least that many (the energy separates over any grouping):
    a mesh of thousands of specks is then labelled in a few problems, not in
    thousands."""
    count, body = connected_components(n_faces, g.dual_i, g.dual_j)
    if min_faces > 0 and count > 1:
        size = np.bincount(body, minlength=count)
        group = np.zeros(count, dtype=np.int64)
        k, fill = 0, 0
        for c in range(count):
            if fill >= min_faces:
                k, fill = k + 1, 0
            group[c], fill = k, fill + size[c]
        count, body = k + 1, group[body]
    ptr = fs.members_indptr
    first = np.minimum(ptr[:-1], max(len(fs.members) - 1, 0))
    label_body = np.where(np.diff(ptr) > 0, body[fs.members[first]] if len(fs.members) else -1, -1)
    return Bodies(int(count), body.astype(np.int64), label_body.astype(np.int64))


def sub_facesets(fs: FaceSets, labels: np.ndarray, local: np.ndarray) -> FaceSets:
    """The face sets ``labels`` ((k,) int64) of ``fs``, their faces renumbered
    by ``local`` ((m,) int64: each face's index in its body)."""
    ptr = fs.members_indptr
    counts = ptr[labels + 1] - ptr[labels]
    idx = np.repeat(ptr[labels] - np.r_[0, np.cumsum(counts)[:-1]], counts) + np.arange(int(counts.sum()))
    return FaceSets(
        label_directions=fs.label_directions[labels],
        direction_index=fs.direction_index[labels],
        sampled=fs.sampled,
        members_indptr=np.r_[0, np.cumsum(counts)].astype(ptr.dtype),
        members=local[fs.members[idx]].astype(np.int32),
        marked=fs.marked[idx],
        flipped=fs.flipped[idx],
        area=fs.area[labels],
        timings_s={},
        frames=None if fs.frames is None else fs.frames[labels],
    )


def _edge_keys(i: np.ndarray, j: np.ndarray, m: int) -> np.ndarray:
    """(e,) int64: one key per unordered face pair."""
    return np.minimum(i, j) * m + np.maximum(i, j)


def _edge_weight(sorted_keys: np.ndarray, sorted_weight: np.ndarray, sub: FaceGraph, faces: np.ndarray,
                 m: int) -> np.ndarray:
    """(e_b,) float64: the whole graph's edge weights (by sorted face-pair key) on a body's dual edges."""
    pos = np.searchsorted(sorted_keys, _edge_keys(faces[sub.dual_i], faces[sub.dual_j], m))
    return sorted_weight[np.minimum(pos, len(sorted_keys) - 1)]


@dataclass
class BodyRuns:
    """Expansion on each body, combined.

    Attributes
    ----------
    best : (m,) int64
        Every body's best labeling, in the whole mesh's labels.
    restarts : list of (m,) int64
        Combined restart r: every body's restart r.
    sweeps, accepted : (R,) int64
        Per combined restart, summed over bodies.
    refined : (R,) bool
        Restart r was refined on some body (multilevel).
    timings_s : dict
        Seconds per optimizer phase, summed over bodies.
    """

    best: np.ndarray
    restarts: list
    sweeps: np.ndarray
    accepted: np.ndarray
    refined: np.ndarray
    timings_s: dict


def minimize_by_body(
    V: np.ndarray,
    F: np.ndarray,
    g: FaceGraph,
    fs: FaceSets,
    bodies: Bodies,
    energy: EnergyOptions,
    expansion: ExpansionOptions,
    progress: Callable[[str, float, str], None] | None = None,
    labels0: np.ndarray | None = None,
    no_seam: np.ndarray | None = None,
    edge_weight: np.ndarray | None = None,
) -> BodyRuns:
    """Expansion on each body's own problem (see the module docstring); one
    body's problem is held at a time.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    g : FaceGraph
        Of ``F``.
    fs : FaceSets
    bodies : Bodies
        :func:`mesh_bodies`.
    energy, expansion : options
    progress : callable, optional
    labels0 : (m,) int64, optional
        Start labeling in the whole mesh's labels.
    no_seam : (m,) bool, optional
    edge_weight : (e,) float64, optional
        Per dual edge of ``g``.
    """
    m, R = len(F), expansion.restarts
    out = BodyRuns(np.zeros(m, dtype=np.int64), [np.zeros(m, dtype=np.int64) for _ in range(R)],
                   np.zeros(R, dtype=np.int64), np.zeros(R, dtype=np.int64), np.zeros(R, dtype=bool), {})
    local = np.zeros(m, dtype=np.int64)
    if edge_weight is not None:  # sorted once, looked up per body
        keys = _edge_keys(g.dual_i, g.dual_j, m)
        order = np.argsort(keys, kind="stable")
        keys, weight = keys[order], edge_weight[order]
    for b in range(bodies.count):
        faces = np.flatnonzero(bodies.body == b)
        labels = np.flatnonzero(bodies.label_body == b)
        local[faces] = np.arange(len(faces))
        if len(labels) == 0:  # no face set reaches this body: its faces stay violations of label 0
            continue
        gb = face_graph(F[faces])
        ew = None if edge_weight is None else _edge_weight(keys, weight, gb, faces, m)
        sub = SegmentationProblem(V, F[faces], gb, sub_facesets(fs, labels, local), energy,
                                  no_seam=None if no_seam is None else no_seam[faces], edge_weight=ew)
        start = None
        if labels0 is not None:  # a label of another body (none should be) falls back to the body's first
            pos = np.minimum(np.searchsorted(labels, labels0[faces]), len(labels) - 1)
            start = np.where(labels[pos] == labels0[faces], pos, 0).astype(np.int64)

        def prog(stage, f, msg, b=b):
            if progress is not None:
                progress(stage, (b + f) / bodies.count, f"body {b + 1}/{bodies.count}: {msg}")

        res = minimize(sub, expansion, prog, start)
        out.best[faces] = labels[res.best.labels]
        for r, run in enumerate(res.runs):
            out.restarts[r][faces] = labels[run.labels]
            out.sweeps[r] += run.sweeps
            out.accepted[r] += run.accepted
            out.refined[r] |= run.refined
        for k, v in res.timings_s.items():
            out.timings_s[k] = out.timings_s.get(k, 0.0) + v
        del sub
    return out


def by_body_result(problem: SegmentationProblem, runs: BodyRuns) -> ExpansionResult:
    """:class:`BodyRuns` as the whole problem's :class:`ExpansionResult`: energies
    on the whole problem; the best run's ``restart`` is -1 (bodies' bests
    come from different restarts), and no run has a history."""
    R = len(runs.restarts)
    per = [RunResult(lab, problem.energy(lab), [], int(runs.sweeps[r]), int(runs.accepted[r]), r,
                     bool(runs.refined[r])) for r, lab in enumerate(runs.restarts)]
    best = RunResult(runs.best, problem.energy(runs.best), [], int(runs.sweeps.sum()), int(runs.accepted.sum()),
                     -1, bool(runs.refined.any()) or R == 0)
    return ExpansionResult(best=best, runs=per, timings_s=dict(runs.timings_s))
