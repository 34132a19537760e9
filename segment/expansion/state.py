"""The optimizer's state: a labeling with per-label counts, per-edge mark codes
and the memo of rejected moves (skipped while nothing that decides them changed)."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from segment.energy import Energy, SegmentationProblem
from segment.expansion.kernels import init_codes


@dataclass
class Rejected:
    """A rejected move of one label, to skip its repetitions.

    ``key`` (:func:`memo_key`) is checked once the movers and edges are
    known, with ``version``: no endpoint of the edges changed since. A move
    without explicit candidates also records ``early`` (phase, seeds digest
    or None for a whole-set move, alpha in use) and its ``footprint``: a
    local move's walked faces, seeds and their neighbours (see
    :func:`local_region`); a whole-set move's fixed edge ends outside its
    movers (alpha's whole set is checked as well: its labels and band
    membership decide the movers). With none of them changed since
    ``version`` and the same vanishing pattern of the labels present among
    the movers (``count[present] == mcount`` equals ``vanish``), the movers,
    the edges and the cut are the same, so the move is skipped before any
    work.
    """

    key: tuple
    version: int
    early: tuple | None = None
    footprint: np.ndarray | None = None
    present: np.ndarray | None = None
    mcount: np.ndarray | None = None
    vanish: np.ndarray | None = None


class State:
    """Labeling with per-label counts and per-edge mark codes for O(move)
    energy deltas."""

    def __init__(self, problem: SegmentationProblem, labels: np.ndarray):
        self.p = problem
        fine = problem.fine
        self.labels = labels.copy()
        self.node = np.full(problem.m, -1, dtype=np.int64)  # per-move scratch
        self.edge_seen = np.zeros(len(problem.ei), dtype=bool)  # per-move scratch
        self.seen = np.zeros(problem.m, dtype=bool)  # per-move scratch (local regions)
        # rejected-move memo: a move whose movers, their neighbourhood's labels,
        # the counts of the labels involved and the phase are all unchanged
        # since it was rejected gives the same cut and is rejected again
        self.version = 0  # accepted moves and band changes so far
        self.changed_at = np.zeros(problem.m, dtype=np.int64)  # version that last changed each face's label or band
        self.rejected: dict[int, Rejected] = {}
        self.band: np.ndarray | None = None  # the band of the current sweep (refinement)
        self.amark = np.zeros(fine.m, dtype=np.uint8)  # per-move scratch: fine faces' marks in alpha
        self.cmark = np.zeros(problem.m if fine is not problem else 0, dtype=np.uint8)  # coarse members of alpha
        self.count = np.bincount(labels, minlength=problem.L)
        self.kargs = problem.edge_kernel_args()  # aligned with the problem's edges
        self.code = np.zeros(len(problem.ei), dtype=np.uint8)
        init_codes(problem.ei, problem.ej, self.labels, self.kargs[0], self.kargs[1],
                    fine.face_indptr, fine.face_labels, fine.face_label_marked, self.code)
        en = problem.energy(self.labels)
        self.hard = problem.hard_score(self.labels)  # weighted: user constraints rank first
        self.seam = en.seam

    def key(self) -> tuple[int, float]:
        return (self.hard, self.seam + self.p.options.label_cost * int((self.count > 0).sum()))

    def set_band(self, band: np.ndarray) -> None:
        """A new sweep's band: faces whose membership flipped count as changed."""
        if self.band is not None:
            flipped = np.flatnonzero(band != self.band)
            if len(flipped):
                self.version += 1
                self.changed_at[flipped] = self.version
        self.band = band

    def energy(self) -> Energy:
        """The exact energy, hard violations counted unweighted."""
        return self.p.energy(self.labels)


def memo_key(state: State, alpha: int, soft: float | None, movers: np.ndarray, present: np.ndarray,
              vanish: np.ndarray) -> tuple:
    """What a move's outcome depends on besides its neighbourhood's labels:
    the phase, the movers (a 128-bit digest), the labels present among them
    and which of those could vanish (all their faces are movers: their
    label costs enter the cut and the acceptance), and whether alpha is in
    use. The counts themselves do not matter, so moves elsewhere that
    change a present label's count leave the memo valid."""
    h = hashlib.blake2b(movers.tobytes(), digest_size=16)
    h.update(present.tobytes())
    h.update(vanish.tobytes())
    return (soft, len(movers), h.digest(), bool(state.count[alpha] > 0))
