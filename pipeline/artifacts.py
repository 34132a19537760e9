"""Helpers shared by the exports: colours, digests, compaction."""

from __future__ import annotations

import colorsys
import hashlib
import os

import numpy as np


def segment_colors(n: int) -> np.ndarray:
    """Distinct colours for ``n`` segments (golden-ratio hues).

    Returns
    -------
    (n, 3) uint8
    """
    return np.array(
        [[int(255 * c) for c in colorsys.hsv_to_rgb((0.13 + i * 0.618034) % 1.0, 0.65, 0.95)] for i in range(n)],
        dtype=np.uint8,
    ).reshape(-1, 3)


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
