"""Initial labelings: greedy set cover of the face sets (Sec. 5.2)."""

from __future__ import annotations

import numba as nb
import numpy as np

from segment.energy import SegmentationProblem

#: Weight of a marked face's area in the greedy cover.
MARKED_WEIGHT = 0.1


@nb.njit(cache=True)
def _scores(indptr, labs, marked, A, L):
    """Per label: marked-discounted area and face count of its set, summed in
    membership order (as ``np.bincount`` would, without (nnz,) temporaries)."""
    score = np.zeros(L)
    count = np.zeros(L)
    for f in range(A.shape[0]):
        for p in range(indptr[f], indptr[f + 1]):
            lab = labs[p]
            score[lab] += (MARKED_WEIGHT if marked[p] else 1.0) * A[f]
            count[lab] += 1.0
    return score, count


@nb.njit(cache=True)
def _uncover(take, indptr, labs, marked, A, score, count):
    """Remove the faces ``take`` from every label's uncovered area and count."""
    for f in take:
        for p in range(indptr[f], indptr[f + 1]):
            lab = labs[p]
            count[lab] -= 1.0
            # exactly 0 once nothing is left, whatever the rounding
            w = MARKED_WEIGHT if marked[p] else 1.0
            score[lab] = score[lab] - w * A[f] if count[lab] > 0 else 0.0


def greedy_labels(
    problem: SegmentationProblem, rng: np.random.Generator | None = None, jitter: float = 0.0
) -> np.ndarray:
    """Initial labeling by greedy set cover.

    Repeatedly takes the face set that covers the most still-uncovered area
    where its faces are unmarked, and gives it the uncovered faces it
    contains. Marked faces count a tenth. A sphere so starts from two
    opposite hemispheres and a cube from two opposite corners, which plain
    expansion from a scattered start cannot always reach.

    Parameters
    ----------
    problem : SegmentationProblem
    rng : numpy.random.Generator, optional
        With ``jitter > 0``, each step's scores are multiplied by random
        factors in [1 - jitter, 1 + jitter] to diversify restarts.
    jitter : float

    Returns
    -------
    (m,) int64
    """
    fsets = problem.facesets
    A = problem.face_area
    # per label: marked-discounted uncovered area and uncovered face count,
    # decremented as faces get covered (each face's label list is read once)
    score, count = _scores(problem.face_indptr, problem.face_labels, problem.face_label_marked, A, problem.L)
    labels = np.full(problem.m, -1, dtype=np.int64)
    remaining = np.ones(problem.m, dtype=bool)
    while remaining.any():
        s: np.ndarray = score
        if rng is not None and jitter > 0:
            s = score * rng.uniform(1 - jitter, 1 + jitter, size=len(score))
        best = int(np.argmax(s))
        if s[best] <= 0:
            # zero-area leftovers: any set containing them
            best = int(np.argmax(count))
        faces = fsets.faces_of(best)
        take = faces[remaining[faces]]
        labels[take] = best
        remaining[take] = False
        _uncover(take, problem.face_indptr, problem.face_labels, problem.face_label_marked, A, score, count)
    return labels
