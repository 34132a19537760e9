"""Synthetic meshes with known geometry, and the shared test meshes in tests/data."""

from __future__ import annotations

import os

import numpy as np

DATA = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data")
#: The repository root.
ROOT = os.path.dirname(os.path.dirname(DATA))


def data_path(name: str) -> str:
    return os.path.join(DATA, name)


def unit(V):
    V = np.asarray(V, dtype=np.float64)
    lo = V.min(axis=0)
    return (V - lo) / (V.max(axis=0) - lo).max()


def fold_surface(nu=40, nv=8):
    """Open strip extruded along y from the curve (t + 1.6 sin t, 0.4 cos t):
    x'(t) < 0 on part of the range, so the strip folds back over itself when
    seen along +z or -z."""
    t = np.linspace(0.0, 2 * np.pi, nu)
    y = np.linspace(0.0, 1.0, nv)
    T, Y = np.meshgrid(t, y, indexing="ij")
    X = T + 1.6 * np.sin(T) + 0.05 * Y  # slight shear: no exactly aligned edges
    Z = 0.4 * np.cos(T) + 0.1 * Y * T
    V = np.stack([X, Y, Z], -1).reshape(-1, 3)
    F = grid_faces(nu, nv)
    return unit(V), F


def grid_faces(nu, nv):
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    F = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )
    return F.astype(np.int64)


def height_grid(n=30, fn=None):
    """Open grid over [0,1]^2 with z = fn(x, y) (or a bump), normals +z."""
    x = np.linspace(0, 1, n)
    X, Y = np.meshgrid(x, x, indexing="ij")
    Z = np.zeros_like(X) if fn is None else fn(X, Y)
    return np.stack([X, Y, Z], -1).reshape(-1, 3), grid_faces(n, n)


def written_pieces(out):
    """The mold pieces a run wrote to ``out/pieces``, each checked closed and
    outward, as Solids (in piece order)."""
    import trimesh

    from mold.pieces import Solid

    solids = []
    for p in sorted((out / "pieces").glob("piece_*.stl")):
        m = trimesh.load(p, process=False)
        m.merge_vertices()
        assert m.is_watertight and m.volume > 0
        solids.append(Solid(np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)))
    return solids
