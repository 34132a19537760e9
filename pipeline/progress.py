"""The pipeline's stages in order, and one overall percent over all of them.

The CLI's bars, the job record and the API report the same
``(stage, fraction, message)`` events; the weights say roughly what share of
a typical run each stage takes, so the overall percent moves evenly.
"""

from __future__ import annotations

#: Stages in the order a run passes them, with their share of the run (sums to 100).
STAGE_WEIGHTS: dict[str, float] = {
    "load": 2.0,
    "facesets": 8.0,
    "segment": 45.0,
    "deform": 10.0,
    "mold": 25.0,
    "print": 0.0,  # print mode: runs in mold's place and shares its weight
    "certify": 10.0,
}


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
