"""Options and results of the optimizer (Sec. 5.2)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from segment.energy import Energy, SegmentationProblem

#: ``strategy="auto"`` runs flat while faces x labels is at most this.
AUTO_THRESHOLD = 3e7
#: ``heal_limit="auto"`` tries every healer on meshes of at most this many faces ...
HEAL_ALL_FACES = 150_000
#: ... and at most this many per screen on larger ones.
AUTO_HEAL_LIMIT = 256


@dataclass(frozen=True)
class ExpansionOptions:
    """Options of the optimizer.

    Attributes
    ----------
    restarts : int
        Independent runs with random label orders; the lowest energy wins
        (Sec. 5.2; default 4). Multilevel: each restart is a start, of which
        the ``refine`` best are refined.
    max_sweeps : int
        Sweeps over all labels per run at most (default 8); a run stops
        earlier when a sweep accepts no move.
    workers : int
        Processes for restarts (default 2).
    seed : int
        Base seed; restart r uses ``default_rng([seed, r])``.
    strategy : {"auto", "multilevel", "flat"}
        multilevel: starts from the fine greedy cover (restart 0) and from
        expansion on face clusters (the others), refined in a band around
        the seams (:mod:`segment.expansion.multilevel`). flat: plain
        full-resolution expansion from greedy covers. auto (default): flat
        while faces x labels is at most :data:`AUTO_THRESHOLD`, where flat
        reaches fewer violations; multilevel above, where flat is too slow.
    refine : int or None
        multilevel: how many starts are refined, those of lowest exact
        energy (default 2: one round on 2 workers; None: all); the others
        are returned unrefined. Refining all rarely wins at twice the time.
        A warm start (``labels0``) runs this many restarts with either
        strategy.
    screen : bool
        Skip expansion moves that cannot be accepted (default True); the
        result is the same either way, off only to check that.
    heal_limit : int, None or "auto"
        Per screen, try at most this many labels not in use among those that
        could heal a violated edge, the ones healing most first (None: all
        of them). "auto" (default): all on meshes of at most
        :data:`HEAL_ALL_FACES` faces, :data:`AUTO_HEAL_LIMIT` on larger ones,
        where the refinement's time goes to healing moves that are rarely
        accepted.
    coarse_heal_limit : int or None
        The same on the coarse cluster graph (default 0: none): clusters
        cannot follow the narrow valid seams that heal a violation, and such
        moves cost most of the coarse time.
    local_rings : int or None
        Multilevel refinement: a label not in use is offered only the faces
        of its set within this many face rings of the violated edges it may
        heal and of the pieces it may take over (default 16; None: its whole
        set within the band), which makes large refinements an order of
        magnitude faster at about the same result.
    """

    restarts: int = 4
    max_sweeps: int = 8
    workers: int = 2
    seed: int = 0
    strategy: Literal["auto", "multilevel", "flat"] = "auto"
    refine: int | None = 2
    screen: bool = True
    heal_limit: int | None | Literal["auto"] = "auto"
    coarse_heal_limit: int | None = 0
    local_rings: int | None = 16

    def resolve(self, problem: SegmentationProblem) -> Literal["flat", "multilevel"]:
        """The strategy used on ``problem``."""
        if self.strategy != "auto":
            return self.strategy
        return "flat" if problem.m * problem.L <= AUTO_THRESHOLD else "multilevel"

    def heals(self, problem: SegmentationProblem) -> int | None:
        """The heal limit used on ``problem``."""
        if self.heal_limit != "auto":
            return self.heal_limit
        return None if problem.m <= HEAL_ALL_FACES else AUTO_HEAL_LIMIT


@dataclass
class RunResult:
    """One restart.

    Attributes
    ----------
    labels : (m,) int64
    energy : Energy
    history : list of tuple(int, float)
        Energy key (hard violations, finite energy) after the initial
        labeling and after every accepted move.
    sweeps : int
    accepted : int
    restart : int
    refined : bool
        False for a multilevel start that was not among the ``refine`` best
        (its labels and energy are the start's).
    """

    labels: np.ndarray
    energy: Energy
    history: list = field(default_factory=list)
    sweeps: int = 0
    accepted: int = 0
    restart: int = 0
    refined: bool = True


@dataclass
class ExpansionResult:
    """Best of all restarts plus each restart's final energy.

    Attributes
    ----------
    best : RunResult
    runs : list of RunResult
        One per restart, in restart order.
    timings_s : dict
        Wall seconds per phase: "coarse" (the cluster problem), "starts" and
        "refine" (multilevel) or "restarts" (flat).
    """

    best: RunResult
    runs: list
    timings_s: dict = field(default_factory=dict)
