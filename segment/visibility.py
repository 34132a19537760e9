"""Global accessibility of face-set members along their direction (Sec. 3.4, 9.1).

The paper checks occlusion only inside a face set (Sec. 5: C2 marks) and
leaves global ray-accessibility to the user (Sec. 3.4): a face whose ray
along its label's direction d hits the surface elsewhere makes that label's
mold piece collide with the cast when it is pulled along d, and the piece's
sweep overlaps the neighbours' pieces. Here such memberships are taken out
of the face sets before the labeling, so the optimizer never chooses them:
an exclusion, not a cost.

A membership (face f in set L with direction d) is *blocked* when f faces d
(not flipped) and the ray from f's centroid along d hits a triangle of the
mesh farther than ``min_distance``: nearer hits are what the deformation of
the relaxed islands (Sec. 6) may still clear, within the deviation
tolerance. A face keeps its blocked memberships when it would be left in no
face set (the verdict then names the piece that cannot leave).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from segment.ambient import RayCaster
from segment.facesets import FaceSets, drop_memberships
from segment.geometry import face_normals_areas

#: Whether blocked memberships leave the face sets (the job's ``accessibility``).
AccessMode = Literal["off", "exclude"]

#: Rays traced per batch (origins and directions: 48 bytes each).
RAY_BATCH = 1 << 20


@dataclass(frozen=True)
class Accessibility:
    """Blocked memberships and what was taken out.

    Attributes
    ----------
    blocked : (nnz,) bool
        Aligned with the face sets' members: the ray along the label's
        direction hits the surface beyond ``min_distance``.
    dropped : (nnz,) bool
        The blocked memberships taken out (a face keeps them when it has no
        other label).
    kept_faces : int
        Faces whose every membership is blocked (kept as they are).
    """

    blocked: np.ndarray
    dropped: np.ndarray
    kept_faces: int


def blocked_memberships(V: np.ndarray, F: np.ndarray, fs: FaceSets, min_distance: float,
                        offset: float = 1e-6, among: np.ndarray | None = None) -> np.ndarray:
    """(nnz,) bool: members of each face set whose ray along its direction is blocked.

    Parameters
    ----------
    V : (n, 3) float64
        Unit-cube vertices.
    F : (m, 3) int64
    fs : FaceSets
    min_distance : float
        Hits nearer than this (unit-cube units) do not count.
    offset : float
        Ray origins are lifted by this along the direction.
    among : (nnz,) bool, optional
        Test only these memberships (the others come out False).
    """
    N, _ = face_normals_areas(V, F)
    C = V[F].mean(1)
    nnz = len(fs.members)
    idx = None if among is None else np.flatnonzero(among)
    rc = RayCaster(V, F)
    out = np.zeros(nnz, dtype=bool)
    tmin = max(float(min_distance), offset) - offset
    # one batch of memberships at a time: (nnz, 3) directions would take 3 GB at 400k faces
    for s in range(0, nnz if idx is None else len(idx), RAY_BATCH):
        k = np.arange(s, min(s + RAY_BATCH, nnz)) if idx is None else idx[s : s + RAY_BATCH]
        d = fs.label_directions[np.searchsorted(fs.members_indptr, k, side="right") - 1]
        f = fs.members[k]
        ok = (np.einsum("ij,ij->i", N[f], d) > 0) & ~fs.flipped[k]
        k, d, f = k[ok], d[ok], f[ok]
        if len(k):
            out[k] = rc.any_hit(C[f] + offset * d, d, tmin=tmin)
    return out


def drop_blocked(V: np.ndarray, F: np.ndarray, fs: FaceSets, min_distance: float) -> tuple[FaceSets, Accessibility]:
    """The face sets without their blocked memberships (see the module docstring).

    Returns
    -------
    FaceSets
    Accessibility
    """
    blocked = blocked_memberships(V, F, fs, min_distance)
    m = len(F)
    left = np.bincount(fs.members[~blocked], minlength=m)
    orphan = (left == 0) & (np.bincount(fs.members, minlength=m) > 0)
    dropped = blocked & ~orphan[fs.members]
    return drop_memberships(fs, dropped), Accessibility(blocked, dropped, int(orphan.sum()))
