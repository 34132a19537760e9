"""How much memory a job needs, estimated before its expensive stages.

The pipeline's largest arrays are the face-set memberships (Sec. 4): about
half of all (face, direction) pairs, held by the face sets and again,
transposed, by the segmentation problem (Sec. 5.2). Everything else is a
few hundred bytes per face in the main process and in each restart worker.
So the peak resident memory of a run is estimated twice:

- before the face sets, from the faces and the direction budget (a face
  faces half of all directions: memberships = m D / 2, a slight
  underestimate, as the relaxation adds a few per cent);
- after them, from their actual number of memberships, before the
  segmentation problem is built.

A job whose estimate exceeds its budget is refused then
(:class:`MemoryBudgetExceeded`, a ``ValueError``), instead of being killed
after minutes of work. The coefficients are fitted to the peak PSS of the
whole process tree that ``bench/bench_pipeline.py`` measures (it prints the
estimate beside it; figures in the CHANGELOG); the job's hard limit
(:mod:`app.memory`) catches what they miss.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
from dataclasses import dataclass

#: PSS of the interpreter with numpy, scipy, numba, trimesh and manifold3d loaded, bytes.
BASE_BYTES = 384 << 20
#: Bytes per face-set membership held while the face sets are assembled
#: (the per-direction sets and the joined arrays: 2 x (int32 face + 2 bools), and work space).
FACESET_BYTES_PER_MEMBERSHIP = 14.0
#: Bytes per membership from the segmentation problem on: the face sets
#: (int32 face + 2 bools), their transpose (int32 label + bool) and the
#: marked rows (int32, about a quarter of the memberships).
SEGMENT_BYTES_PER_MEMBERSHIP = 12.0
#: Bytes per face of the mesh, graph, deformation and pieces in the main process.
MAIN_BYTES_PER_FACE = 1500.0
#: Bytes per face a restart worker allocates of its own (labels, move state, max-flow graph).
WORKER_BYTES_PER_FACE = 700.0
#: Bytes per membership a removal round adds: its own labeling problem and
#: restart workers beside the first result, which is kept (fitted to the
#: measured peaks in CHANGELOG).
ROUND_BYTES_PER_MEMBERSHIP = 30.0


@dataclass(frozen=True)
class MemoryEstimate:
    """An estimated peak resident memory.

    Attributes
    ----------
    bytes : int
        Estimated peak of the job's processes together.
    basis : str
        What it was estimated from, for messages.
    """

    bytes: int
    basis: str


class MemoryBudgetExceeded(ValueError):
    """A job's estimated memory exceeds its budget (the job is refused, not retried)."""

    def __init__(self, estimate: MemoryEstimate, budget: int):
        self.estimate, self.budget = estimate, budget
        super().__init__(
            f"the job needs about {describe(estimate.bytes)} of memory (estimated from {estimate.basis}), more "
            f"than its memory budget of {describe(budget)}: use fewer directions or restarts, decimate the mesh, "
            "or raise the budget"
        )


def describe(n_bytes: int) -> str:
    """``n_bytes`` for a message: ``3.5 GiB``."""
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20)):
        if n_bytes >= size:
            return f"{n_bytes / size:.3g} {unit}"
    return f"{n_bytes} bytes"


def _later_stages(n_faces: int, memberships: int, workers: int, rounds: bool) -> float:
    """Peak from the segmentation on: memberships, mesh-sized arrays, restart
    workers, and a removal round's second labeling when ``rounds``."""
    return (BASE_BYTES + (SEGMENT_BYTES_PER_MEMBERSHIP + rounds * ROUND_BYTES_PER_MEMBERSHIP) * memberships
            + MAIN_BYTES_PER_FACE * n_faces + max(1, workers) * WORKER_BYTES_PER_FACE * n_faces)


def estimate_before_facesets(n_faces: int, directions: int, workers: int,
                             facesets_only: bool = False, rounds: bool = False) -> MemoryEstimate:
    """The peak of the run, from the faces and the direction budget.

    Parameters
    ----------
    n_faces : int
        Triangles of the cleaned mesh.
    directions : int
        Direction budget (Sec. 4.3).
    workers : int
        Restart worker processes (:func:`segment.expansion.driver.restart_processes`).
    facesets_only : bool
        The run stops after the face sets.
    rounds : bool
        The run has removal rounds (:func:`pipeline.run.runs_removal_rounds`).
    """
    memberships = n_faces * directions // 2
    need = BASE_BYTES + FACESET_BYTES_PER_MEMBERSHIP * memberships + MAIN_BYTES_PER_FACE * n_faces
    if not facesets_only:
        need = max(need, _later_stages(n_faces, memberships, workers, rounds))
    return MemoryEstimate(int(need), f"{n_faces:,} faces x {directions} directions")


def estimate_after_facesets(n_faces: int, memberships: int, workers: int, rounds: bool = False) -> MemoryEstimate:
    """The peak from the segmentation on, from the face sets' actual size.

    Parameters
    ----------
    n_faces : int
    memberships : int
        Face-set memberships (``len(FaceSets.members)``).
    workers : int
        Restart worker processes.
    rounds : bool
        The run has removal rounds.
    """
    need = _later_stages(n_faces, memberships, workers, rounds)
    return MemoryEstimate(int(need), f"{memberships:,} face-set memberships of {n_faces:,} faces")


def check_budget(estimate: MemoryEstimate, budget: int) -> None:
    """Raise :class:`MemoryBudgetExceeded` when ``estimate`` exceeds ``budget`` bytes (0: no budget)."""
    if budget > 0 and estimate.bytes > budget:
        raise MemoryBudgetExceeded(estimate, budget)


def release_freed() -> None:
    """Hand memory freed by a finished stage back to the system.

    glibc keeps freed small and medium blocks in its heap, so a process's
    resident memory stays near the peak of its largest stage; ``malloc_trim``
    returns the free pages (0.17 of 0.74 GB after the segmentation of a
    100k-face mesh). A no-op where the C library has no ``malloc_trim``.
    """
    gc.collect()
    name = ctypes.util.find_library("c")
    if name is None:
        return
    trim = getattr(ctypes.CDLL(name), "malloc_trim", None)
    if trim is not None:
        trim(0)
