"""Fabrication-direction sampling on the Gauss sphere (Herholz et al. 2015, Sec. 4, 4.3).

A seeded, near-uniform Fibonacci set is refined adaptively: part of the budget
is spent in small caps around the local maxima of the largest face-set area
per direction (Sec. 4.3, Fig. 5).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class DirectionOptions:
    """Options of the direction sampler.

    Attributes
    ----------
    budget : int
        Total number of directions (default 600, as in Sec. 8.1).
    adaptive_fraction : float
        Fraction of the budget spent near local maxima of the largest
        face-set area (default 0.3; 0 gives a uniform set).
    neighbours : int
        A direction is a local maximum when its area is >= that of its
        ``neighbours`` nearest sampled directions (default 8).
    """

    budget: int = 600
    adaptive_fraction: float = 0.3
    neighbours: int = 8


def fibonacci_sphere(n: int, rng: np.random.Generator) -> np.ndarray:
    """Near-uniform, antipodally symmetric unit vectors.

    A Fibonacci lattice on the upper hemisphere under a random rotation, plus
    the antipode of every point. Molds need opposite directions: a sphere is
    covered by two hemispheres only when their directions are exactly
    opposite, which an asymmetric lattice never samples.

    Parameters
    ----------
    n : int
        Number of directions (rounded up to even).
    rng : numpy.random.Generator
        Seeded generator; picks the rotation.

    Returns
    -------
    (2 * ceil(n / 2), 3) float64
        Unit vectors; row ``k + n // 2`` is the antipode of row ``k``.
    """
    h = (n + 1) // 2
    i = np.arange(h, dtype=np.float64) + 0.5
    z = 1.0 - i / h
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    P = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1) @ random_rotation(rng).T
    return np.concatenate([P, -P])


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation matrix (3, 3) from a seeded generator."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def local_maxima(D: np.ndarray, score: np.ndarray, k: int) -> np.ndarray:
    """Indices of directions whose score is >= that of their k nearest neighbours.

    Parameters
    ----------
    D : (n, 3) float64
        Unit directions.
    score : (n,) float64
        Value per direction (largest face-set area).
    k : int

    Returns
    -------
    (p,) int64
        Indices of local maxima, highest score first.
    """
    k = min(k + 1, len(D))
    _, nb = cKDTree(D).query(D, k=k)
    is_max = (score[:, None] >= score[nb]).all(axis=1)
    idx = np.flatnonzero(is_max)
    return idx[np.argsort(-score[idx], kind="stable")]


def refine_directions(
    D: np.ndarray,
    score: np.ndarray,
    n_new: int,
    rng: np.random.Generator,
    neighbours: int = 8,
) -> np.ndarray:
    """New directions in caps around the local maxima of ``score``.

    Each maximum receives a share of ``n_new // 2`` proportional to its
    score; the new directions are spread uniformly in a cap whose radius is
    the mean spacing of the initial set, so refinement resolves the peak
    without leaving its basin. Every new direction comes with its antipode.

    Returns
    -------
    (2 * (n_new // 2), 3) float64
        Unit vectors.
    """
    n_new = n_new // 2
    if n_new <= 0:
        return np.zeros((0, 3))
    peaks = local_maxima(D, score, neighbours)
    w = score[peaks] - score.min() + 1e-12
    share = np.floor(n_new * w / w.sum()).astype(np.int64)
    share[: n_new - share.sum()] += 1  # distribute the remainder to the best peaks
    spacing = np.sqrt(4.0 * np.pi / len(D))  # mean angular spacing (radians)
    out = []
    for p, s in zip(peaks, share, strict=False):
        if s == 0:
            continue
        out.append(_cap_samples(D[p], spacing, int(s), rng))
    P = np.concatenate(out, axis=0)
    return np.concatenate([P, -P])


def _cap_samples(c: np.ndarray, radius: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """n directions spread over the spherical cap of angular ``radius`` around c."""
    i = np.arange(n) + rng.uniform(0.0, 1.0)
    theta = radius * np.sqrt(i / n)  # area-uniform radial spacing
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    a = np.array([1.0, 0.0, 0.0]) if abs(c[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(c, a)
    u /= np.linalg.norm(u)
    v = np.cross(c, u)
    P = (
        np.cos(theta)[:, None] * c
        + np.sin(theta)[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)
    )
    return P / np.linalg.norm(P, axis=1, keepdims=True)


def sample_directions(
    score_fn: Callable[[np.ndarray], np.ndarray],
    options: DirectionOptions,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Adaptive direction sampling.

    Parameters
    ----------
    score_fn : callable
        Maps (k, 3) directions to (k,) largest face-set area per direction.
    options : DirectionOptions
    rng : numpy.random.Generator

    Returns
    -------
    D : (about budget, 3) float64
        Unit directions (budget rounded to even); the uniform set first, then
        the refinement; the set is closed under negation.
    score : (budget,) float64
        ``score_fn`` of every returned direction.
    """
    n_adapt = 2 * int(round(options.budget * options.adaptive_fraction / 2))
    n0 = max(2, options.budget - n_adapt)
    D0 = fibonacci_sphere(n0, rng)
    s0 = score_fn(D0)
    D1 = refine_directions(D0, s0, options.budget - n0, rng, options.neighbours)
    s1 = score_fn(D1) if len(D1) else np.zeros(0)
    return np.concatenate([D0, D1]), np.concatenate([s0, s1])
