"""Alpha-expansion with label costs (Herholz et al. 2015, Sec. 5.2).

Boykov-Veksler-Zabih 2001 expansion moves with the label-cost construction of
Delong-Osokin-Isack-Boykov 2012, on PyMaxflow.

One move for label alpha is a binary problem over the faces that may take
alpha (alpha's face set) and do not have it yet; x_p = 1 means "switch to
alpha". Every other face is fixed and its edges to movers become unary terms.
For an edge (p, q) with current labels a, b:

    E00 = V(a, b), E01 = V(a, alpha), E10 = V(alpha, b), E11 = 0.

It is submodular iff E00 <= E01 + E10, which always holds when E00 is finite
(a != b and neither equals alpha gives E01 + E10 >= 2|e|). Where the current
labeling already pays a hard term (E00 = big) the term is truncated by
raising the smaller of E01, E10 until E00 = E01 + E10, so the move stays a
valid cut and still rewards fixing the violated edge. A label L != alpha whose
faces are all movers gets an auxiliary node z_L that pays lambda while z_L
stays on the source side, with infinite edges p -> z_L from each face of L:
if any such face keeps L, z_L must stay and lambda is paid. Alpha's own cost
when alpha is new is not representable in the cut; the move is computed
without it and accepted only if the exact energy (counting it) decreases.

Every candidate move is checked against the exact energy, compared
lexicographically as (hard violations, finite energy); a move that would
raise it is rejected, so the energy never rises between accepted moves.

A move's terms come from one compiled pass over its edges that reads, per
edge, four cached mark bits of the current labeling (is each face marked in
each end's label) and each fine face's mark in alpha, scattered from alpha's
row of the face sets; accepted moves update the bits from the same scatter.
No per-face label list is searched during the moves.

Most moves to labels not in use are screened out exactly before they are
built (:func:`segment.expansion.screen.screen_moves`): with the label cost above the whole seam cost
such a move can only be accepted by healing violated edges worth more than a
label (a softened phase) or any (exact phase), or by taking over a piece.

A start with violated hard terms (a greedy cover rarely is feasible) is
first improved in warm-up phases where the hard terms cost a finite amount
that grows tenfold per phase, up to ten label costs (notes: "run the first sweep with the hard
terms softened and raise them afterwards"); the exact, monotone phase
follows. The history records the exact energy after each warm-up phase and
after every accepted exact move.

Modules: :mod:`~segment.expansion.options` (options, results),
:mod:`~segment.expansion.start` (greedy covers), :mod:`~segment.expansion.kernels`
(compiled move terms), :mod:`~segment.expansion.state` (labeling state and the
rejected-move memo), :mod:`~segment.expansion.move` (one move),
:mod:`~segment.expansion.screen` (which moves could be accepted),
:mod:`~segment.expansion.run` (one run of sweeps),
:mod:`~segment.expansion.multilevel` (coarse starts, band refinement) and
:mod:`~segment.expansion.driver` (restarts on worker processes).
"""

from segment.expansion.driver import minimize
from segment.expansion.move import expansion_move
from segment.expansion.multilevel import coarse_problem, multilevel_refine, multilevel_run, multilevel_start
from segment.expansion.options import ExpansionOptions, ExpansionResult, RunResult
from segment.expansion.run import run_expansion
from segment.expansion.screen import screen_moves, seam_band, worth_trying
from segment.expansion.start import greedy_labels
from segment.expansion.state import State

__all__ = [
    "ExpansionOptions",
    "ExpansionResult",
    "RunResult",
    "State",
    "coarse_problem",
    "expansion_move",
    "greedy_labels",
    "minimize",
    "multilevel_refine",
    "multilevel_run",
    "multilevel_start",
    "run_expansion",
    "screen_moves",
    "seam_band",
    "worth_trying",
]
