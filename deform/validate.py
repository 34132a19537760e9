"""Independent height-field check of a segment (Herholz et al. 2015, Sec. 3, C1 and C2).

A segment is a height field for d when every face is front-facing (C1,
d . n >= 0) and no two faces overlap in projection along d (C2). The check
uses only the final geometry, not how it was produced.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from segment.geometry import TOL, face_normals_areas
from segment.occlusion import overlapped_faces


@dataclass(frozen=True)
class HeightFieldCheck:
    """Result of the check.

    Attributes
    ----------
    back_facing : int
        Faces with d . n < -tol (C1 violations).
    overlapping : int
        Faces overlapping another face in projection (C2 violations).
    """

    back_facing: int
    overlapping: int

    @property
    def ok(self) -> bool:
        return self.back_facing == 0 and self.overlapping == 0


def check_height_field(V: np.ndarray, F: np.ndarray, d: np.ndarray, tol: float | None = None) -> HeightFieldCheck:
    """Check C1 and C2 for faces F along d.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    d : (3,) float64
        Unit direction.
    tol : float, optional
        C1 tolerance on d . n (default ``TOL.front_dot``).
    """
    tol = TOL.front_dot if tol is None else tol
    N, _ = face_normals_areas(V, F)
    back = N @ d < -tol
    over = overlapped_faces(V, F, d)
    return HeightFieldCheck(int(back.sum()), int(over.sum()))
