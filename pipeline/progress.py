"""The pipeline's stages in order, and one overall percent over all of them.

The CLI's bars, the job record and the API report the same
``(stage, fraction, message)`` events; the weights say roughly what share of
a typical run each stage takes, so the overall percent moves evenly.
"""

from __future__ import annotations

from collections.abc import Callable

Progress = Callable[[str, float, str], None]

#: Stages in the order a run passes them, with their share of the run (sums to 100).
STAGE_WEIGHTS: dict[str, float] = {
    "load": 2.0,
    "facesets": 8.0,
    "segment": 45.0,
    "deform": 10.0,
    "mold": 10.0,
    "print": 0.0,  # print mode: runs in mold's place and shares its weight
    "repair": 13.0,  # removal rounds: segment, deform and mold again, reported as one stage
    "channels": 2.0,  # mold mode: sprue and vents cut into the pieces
    "fasteners": 2.0,  # mold mode: flanges and keys
    "export": 3.0,
    "certify": 5.0,
}
#: The stages a repair round runs again, reported within ``repair``.
ROUND_STAGES = ("segment", "deform", "mold")


def overall_percent(stage: str | None, percent: float, status: str | None = None) -> float:
    """Percent of the whole run done when ``stage`` is ``percent`` done.

    Parameters
    ----------
    stage : str or None
        A stage name of :data:`STAGE_WEIGHTS`; anything else (queued,
        starting) counts as nothing done.
    percent : float
        Progress of that stage, 0-100.
    status : str, optional
        The job's status: ``succeeded`` is 100.

    Returns
    -------
    float
        0-100, rounded to 0.1.
    """
    if status == "succeeded":
        return 100.0
    if stage not in STAGE_WEIGHTS:
        return 0.0
    if stage == "print":
        stage = "mold"
    done = 0.0
    for name, w in STAGE_WEIGHTS.items():
        if name == stage:
            done += w * max(0.0, min(100.0, percent)) / 100.0
            break
        done += w
    return round(min(100.0, done), 1)


def within_rounds(progress: Progress, stage: str, k: int, rounds: int, name: str = "round") -> Progress:
    """The progress of round ``k`` (0-based) of at most ``rounds``, reported as
    ``stage``: the round's own events (:data:`ROUND_STAGES`) map onto its share
    of that stage, so that the overall percent never goes back.

    Parameters
    ----------
    progress : callable
        ``progress(stage, fraction, message)`` to report to.
    stage : str
        The stage the rounds are reported as (``repair``: removal rounds;
        ``deform``: the deformation passes of the deviation repair).
    k, rounds : int
        This round and the most there may be.
    name : str
        What the messages call a round.
    """
    w = [STAGE_WEIGHTS[s] for s in ROUND_STAGES]

    def report(inner: str, fraction: float, message: str) -> None:
        done = 0.0
        for st, wi in zip(ROUND_STAGES, w, strict=True):
            if st == inner:
                done += wi * max(0.0, min(1.0, fraction))
                break
            done += wi
        progress(stage, (k + done / sum(w)) / rounds, f"{name} {k + 1}/{rounds}: {inner} {message}".rstrip())

    return report
