"""Build-volume constraint C4 by trimming face sets (Herholz et al. 2015, Sec. 4.2).

Each face set is expressed in a frame aligned with its fabrication direction
(w = d) and the principal directions of its footprint (u, v). If its extent
exceeds the build box (dx, dy along u, v in either order; dz along d), the
set is trimmed to the placement of the box that keeps the most surface area:
face areas are binned into a voxel grid of the frame, a 3D summed-area table
gives every box placement's area at once, and the best placement wins. Only
faces whose three corners lie inside the box are kept; their occlusion marks
are recomputed (a subset overlaps less). Faces left in no trimmed set get
extra sets: the set of the direction along their own normal, trimmed to the
best placement that contains them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from segment.facesets import FaceSets
from segment.geometry import face_normals_areas
from segment.occlusion import occlusion_marks


@dataclass(frozen=True)
class BuildBox:
    """Build box, unit-cube units.

    Attributes
    ----------
    dx, dy : float
        Extent across the fabrication direction (either order).
    dz : float
        Extent along the fabrication direction.
    voxels : int
        Voxels along the box's shortest side (resolution of the placement).
    """

    dx: float
    dy: float
    dz: float
    voxels: int = 12


def frame(points: np.ndarray, weights: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(3, 3) rows u, v, d: principal directions of the points projected orthogonally to d."""
    d = d / np.linalg.norm(d)
    P = points - (points @ d)[:, None] * d
    c = (weights[:, None] * P).sum(0) / max(weights.sum(), 1e-300)
    Q = P - c
    C = (weights[:, None, None] * Q[:, :, None] * Q[:, None, :]).sum(0)
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(a, d)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    B = np.stack([e1, e2])
    w, vecs = np.linalg.eigh(B @ C @ B.T)
    u = vecs[:, np.argmax(w)] @ B
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    return np.stack([u, v, d])


def _best_window(coords: np.ndarray, area: np.ndarray, size: np.ndarray, h: float,
                 must: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Lower corner of the box of ``size`` maximising the area of points inside (summed-area table).

    coords : (k, 3) point coordinates; area : (k,) weights; size : (3,) box; h : voxel size.
    must : (3,) a point the box has to contain, optional.
    """
    lo = coords.min(0)
    idx = np.floor((coords - lo) / h).astype(np.int64)
    dims = idx.max(0) + 1
    grid = np.zeros(dims)
    np.add.at(grid, tuple(idx.T), area)
    S = np.zeros(dims + 1)
    S[1:, 1:, 1:] = grid.cumsum(0).cumsum(1).cumsum(2)
    n = np.maximum(np.floor(size / h).astype(np.int64), 1)
    n = np.minimum(n, dims)
    a, b, c = n
    win = (S[a:, b:, c:] - S[:-a, b:, c:] - S[a:, :-b, c:] - S[a:, b:, :-c]
           + S[:-a, :-b, c:] + S[:-a, b:, :-c] + S[a:, :-b, :-c] - S[:-a, :-b, :-c])
    if must is not None:
        m = np.floor((must - lo) / h).astype(np.int64)
        ok = np.zeros(win.shape, dtype=bool)
        sl = tuple(slice(max(0, m[i] - n[i] + 1), min(win.shape[i], m[i] + 1)) for i in range(3))
        ok[sl] = True
        win = np.where(ok, win, -1.0)
    best = np.unravel_index(int(np.argmax(win)), win.shape)
    return lo + np.array(best) * h, float(win[best])


def trim_face_set(V: np.ndarray, F: np.ndarray, faces: np.ndarray, d: np.ndarray, box: BuildBox,
                  A: np.ndarray, must_face: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The faces of one face set that the best box placement keeps (sorted), and the frame.

    Tries both assignments of (dx, dy) to the principal axes (u, v); the
    returned (3, 3) frame has its rows (u, v, d) ordered so that the box is
    (dx, dy, dz) along them.
    """
    C = V[F[faces]].mean(1)
    R = frame(C, A[faces], d)
    corners = V[F[faces]] @ R.T  # (k, 3, 3) in (u, v, w)
    cmin, cmax = corners.min(1), corners.max(1)
    ext = cmax.max(0) - cmin.min(0)
    cc = C @ R.T
    must = None if must_face is None else cc[np.searchsorted(faces, must_face)]
    best_keep, best_area, best_R = None, -1.0, R
    for k, (sx, sy) in enumerate(((box.dx, box.dy), (box.dy, box.dx))):
        size = np.array([sx, sy, box.dz])
        if np.all(ext <= size):
            return faces, (R if k == 0 else np.stack([R[1], -R[0], R[2]]))
        h = min(size) / box.voxels
        lo, _ = _best_window(cc, A[faces], size, h, must)
        # centre the box on the window (the window has whole voxels, at most the box)
        n = np.minimum(np.maximum(np.floor(size / h), 1) * h, size)
        lo = lo - (size - n) / 2
        inside = np.all(cmin >= lo - 1e-12, axis=1) & np.all(cmax <= lo + size + 1e-12, axis=1)
        ar = float(A[faces[inside]].sum())
        if ar > best_area:
            best_keep, best_area = faces[inside], ar
            best_R = R if k == 0 else np.stack([R[1], -R[0], R[2]])  # (dx, dy, dz) along rows 0, 1, 2
    return best_keep, best_R  # type: ignore[return-value]  # best_keep is set on the first pass


def trim_face_sets(V: np.ndarray, F: np.ndarray, fs: FaceSets, box: BuildBox) -> FaceSets:
    """Face sets trimmed to the build box, with recomputed marks and full coverage."""
    N, A = face_normals_areas(V, F)
    members, dirs, didx, frames = [], [], [], []
    for j in range(fs.n_labels):
        keep, R = trim_face_set(V, F, fs.faces_of(j), fs.label_directions[j], box, A)
        if len(keep):
            members.append(keep)
            dirs.append(fs.label_directions[j])
            didx.append(int(fs.direction_index[j]))
            frames.append(R)
    covered = np.zeros(len(F), dtype=bool)
    for mset in members:
        covered[mset] = True
    # coverage: extra trimmed sets around uncovered faces (from the largest set holding each)
    by_area = np.argsort(-fs.area, kind="stable")
    while not covered.all():
        f = int(np.flatnonzero(~covered)[0])
        j = next(int(j) for j in by_area if np.isin(f, fs.faces_of(j)))
        keep, R = trim_face_set(V, F, fs.faces_of(j), fs.label_directions[j], box, A, must_face=f)
        if not np.isin(f, keep):  # a face larger than the box: kept alone, and the pieces report the excess
            keep = np.array([f], dtype=np.int64)
        members.append(keep)
        dirs.append(fs.label_directions[j])
        didx.append(int(fs.direction_index[j]))
        frames.append(R)
        covered[keep] = True
    marked, flipped = [], []
    for mset, d in zip(members, dirs, strict=False):
        flipped.append(N[mset] @ d < 0)
        marked.append(occlusion_marks(V, F[mset], N[mset], d))
    indptr = np.zeros(len(members) + 1, dtype=np.int64)
    np.cumsum([len(x) for x in members], out=indptr[1:])
    return FaceSets(
        label_directions=np.array(dirs), direction_index=np.array(didx, dtype=np.int64), sampled=fs.sampled,
        members_indptr=indptr, members=np.concatenate(members), marked=np.concatenate(marked),
        flipped=np.concatenate(flipped), area=np.array([A[x].sum() for x in members]),
        timings_s=fs.timings_s, frames=np.array(frames),
    )
