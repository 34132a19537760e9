"""Helpers shared by the exports: colours, digests, compaction."""

from __future__ import annotations

import hashlib
import os
from functools import lru_cache

import numpy as np


def _srgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """(k, 3) sRGB in [0, 1] to CIELAB (D65)."""
    lin = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    xyz = lin @ np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]).T
    xyz /= np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[:, 1] - 16, 500 * (f[:, 0] - f[:, 1]), 200 * (f[:, 1] - f[:, 2])], axis=1)


@lru_cache(maxsize=8)
def _palette(n: int) -> np.ndarray:
    """Greedy farthest-point colours in CIELAB among mid-light sRGB candidates (as Glasbey et al. 2007)."""
    g = np.linspace(0.0, 1.0, 17)
    cand = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    lab = _srgb_to_lab(cand)
    ok = (lab[:, 0] > 40) & (lab[:, 0] < 88)  # readable on white and on dark shading
    cand, lab = cand[ok], lab[ok]
    first = int(np.argmin(np.linalg.norm(cand - [0.33, 0.55, 0.95], axis=1)))  # a blue, as before
    dist = np.linalg.norm(lab - lab[first], axis=1)
    picked = [first]
    for _ in range(n - 1):
        k = int(np.argmax(dist))
        picked.append(k)
        dist = np.minimum(dist, np.linalg.norm(lab - lab[k], axis=1))
    return np.round(cand[picked] * 255).astype(np.uint8)


def segment_colors(n: int) -> np.ndarray:
    """Colours for ``n`` segments that stay distinct for 30 and more: each the
    candidate farthest in CIELAB from all chosen before.

    Returns
    -------
    (n, 3) uint8
    """
    return _palette(max(1, int(n)))[:n].reshape(-1, 3).copy()


def sha256_file(path: str) -> str:
    """Hex sha256 of a file, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def artifact_entry(out_dir: str, name: str) -> dict:
    """``{"name", "size", "sha256"}`` of the file ``name`` under ``out_dir``."""
    path = os.path.join(out_dir, name)
    return {"name": name, "size": os.path.getsize(path), "sha256": sha256_file(path)}


def compact(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop unreferenced vertices, keeping their order.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64

    Returns
    -------
    V : (k, 3) float64
        The referenced vertices.
    F : (m, 3) int64
        Faces indexing them.
    """
    used = np.unique(F)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]
