"""Deviation metrics between the input and the deformed surface (Sec. 6, 8.4)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def surface_samples(V: np.ndarray, F: np.ndarray, levels: int = 2) -> np.ndarray:
    """Deterministic surface samples: every vertex plus a regular barycentric
    grid of ``levels`` subdivisions inside every face.

    Returns
    -------
    (k, 3) float64
    """
    pts = [V[np.unique(F)]]
    n = levels + 1
    for i in range(n + 1):
        for j in range(n + 1 - i):
            k = n - i - j
            if (i, j, k).count(0) >= 2:
                continue  # corners are the vertices
            w = np.array([i, j, k], dtype=np.float64) / n
            pts.append(w[0] * V[F[:, 0]] + w[1] * V[F[:, 1]] + w[2] * V[F[:, 2]])
    return np.concatenate(pts)


def hausdorff(V1: np.ndarray, F1: np.ndarray, V2: np.ndarray, F2: np.ndarray, levels: int = 2) -> float:
    """Symmetric Hausdorff distance between two meshes, sampled.

    The distance from each sample of one surface to the nearest sample of the
    other, maximised both ways. Identical meshes give exactly 0; otherwise it
    over-estimates the true distance by at most about the sample spacing
    (edge length / (levels + 1)).
    """
    P1 = surface_samples(V1, F1, levels)
    P2 = surface_samples(V2, F2, levels)
    d12, _ = cKDTree(P2).query(P1)
    d21, _ = cKDTree(P1).query(P2)
    return float(max(d12.max(), d21.max()))
