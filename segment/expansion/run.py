"""One alpha-expansion run: warm-up phases with softened hard terms, then exact
sweeps in random label orders (Sec. 5.2)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np

from segment.energy import SegmentationProblem
from segment.expansion.move import expansion_move
from segment.expansion.options import RunResult
from segment.expansion.screen import screen_moves, seam_band
from segment.expansion.state import State


def run_expansion(
    problem: SegmentationProblem,
    labels0: np.ndarray,
    rng: np.random.Generator,
    max_sweeps: int,
    progress: Callable[[float, str], None] | None = None,
    restart: int = 0,
    band_rings: int | None = None,
    screen: bool = True,
    heal_limit: int | None = None,
    local_rings: int | None = None,
    local_min: int = 0,
    local_heal: Literal["first", "all"] = "all",
) -> RunResult:
    """One alpha-expansion run from ``labels0`` with random label orders per sweep.

    The defaults are a plain full-resolution run with whole-set moves in
    every phase (what flat restarts use); the multilevel refinement passes
    its band and local-move settings (:mod:`segment.expansion.multilevel`).

    With ``band_rings`` set, every sweep only moves faces within that many
    rings of a seam of the labeling at the sweep's start (refinement).

    Moves that cannot be accepted are not built (:func:`worth_trying`): with
    a label cost above the whole seam cost, a label not in use pays off only
    by healing a violated edge or by taking over a whole piece. With
    ``local_rings`` set, such a move is local when alpha's whole set (within
    the band) has more than ``local_min`` faces: it only offers alpha to the
    faces of its set within that many rings (of the problem's graph) of the
    violated edges it may heal and of the pieces it may take over. With
    ``local_heal="first"`` a local move that may only heal (no takeover) is
    tried in the first phase only.
    """
    state = State(problem, labels0)
    local = screen and local_rings is not None
    history = [state.key()]
    accepted = 0
    sweeps = 0
    skipped = 0
    # Warm-up: while hard terms are violated, sweep with them softened to a
    # finite cost that grows tenfold per phase; then the exact energy.
    base = max(0.01 * problem.options.label_cost,
               10.0 * float(np.median(problem.length)) if len(problem.length) else 0.0)
    # the last soft phase makes a violation dearer than a label, so the exact
    # phase does not start from a labeling that saved labels by breaking seams
    top = max(1000 * base, 10 * problem.options.label_cost)
    phases: list[float | None] = []
    if state.hard:
        c = base
        while c < top:
            phases.append(c)
            c *= 10
        phases.append(top)
    phases.append(None)
    n_total = max_sweeps + len(phases) - 1
    for phase, soft in enumerate(phases):
        for _sweep in range(max_sweeps if soft is None else max(1, max_sweeps // 2)):
            if soft is not None and state.hard == 0:
                break
            sweeps += 1
            changed = False
            order = rng.permutation(problem.L)
            movable = None
            if band_rings is not None:
                movable = seam_band(problem, state.labels, band_rings)
                state.set_band(movable)
            scr = screen_moves(problem, state, movable, heal_limit, soft, local) if screen else None
            worth = scr.worth if screen else np.ones(problem.L, dtype=bool)
            for t, alpha in enumerate(order):
                if not worth[alpha]:
                    skipped += 1
                    continue
                is_local = False
                if local and scr.local[alpha]:  # local when alpha's set within the band is large
                    whole = problem.facesets.faces_of(alpha)
                    is_local = bool((len(whole) if movable is None else np.count_nonzero(movable[whole])) > local_min)
                if is_local:
                    if phase > 0 and local_heal == "first" and not scr.takes(int(alpha)):
                        skipped += 1
                        continue
                    moved = expansion_move(
                        state, int(alpha), soft, seeds=scr.seeds_of(int(alpha)), rings=local_rings or 0, movable=movable
                    )
                else:  # alpha's set within the band
                    moved = expansion_move(state, int(alpha), soft, movable=movable)
                if moved:
                    accepted += 1
                    changed = True
                    if screen:
                        scr = screen_moves(problem, state, movable, heal_limit, soft, local)
                        worth = scr.worth
                    if soft is None:
                        history.append(state.key())
                if progress is not None and t % 64 == 0:
                    progress(
                        min(1.0, (sweeps - 1 + t / problem.L) / n_total), f"sweep {sweeps}, energy {state.key()[1]:.4g}"
                    )
            if not changed:
                break
        if soft is not None:
            history.append(state.key())
    return RunResult(state.labels, state.energy(), history, sweeps, accepted, restart)
