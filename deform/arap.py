"""Constrained per-face as-rigid-as-possible deformation (Herholz et al. 2015, Sec. 6).

Energy (Eq. 13), per face t with rest edges e_jk = v_j - v_k and cotangent
weights w_jk^t (half the cotangent of the angle opposite edge jk in t):

    E(V', R) = sum_t sum_{jk in t} w_jk^t || (v'_j - v'_k) - R_t e_jk ||^2

minimised by alternation: the global step solves the cotangent Laplacian
system for the free vertices (factorised once in the constructor); the local
step sets R_t to the closest rotation of S_t = sum_jk w_jk e_jk e'_jk^T
(batched SVD, Eq. 10-11) and, where the rotated rest normal would face away
from the fabrication direction (d . R_t n_t < 0), replaces it by R*_t R_t,
the shortest rotation turning R_t n_t into the plane orthogonal to d
(Sec. 6.3, Eq. 15), pushed a small margin past it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from segment.geometry import face_normals_areas


@dataclass(frozen=True)
class ArapOptions:
    """Options of the constrained ARAP solve.

    Attributes
    ----------
    max_iter : int
        Iteration cap (default 30; the paper uses about 10).
    tol : float
        Stop when the relative energy change falls below this (default 1e-5).
    margin : float
        Radians past the plane orthogonal to d that constrained rotations aim
        for, so the least-squares fit lands on the front side (default 0.02).
    """

    max_iter: int = 30
    tol: float = 1e-5
    margin: float = 0.02


@dataclass
class ArapResult:
    """Outcome of one solve.

    Attributes
    ----------
    V : (n, 3) float64
        Deformed vertices (fixed ones exactly at their targets).
    energy : list of float
        Eq. 13 after every iteration.
    iterations : int
    constrained : (m,) bool
        Faces whose rotation was constrained in the last local step.
    """

    V: np.ndarray
    energy: list = field(default_factory=list)
    iterations: int = 0
    constrained: np.ndarray | None = None


def cotan_weights(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Half-cotangent weights per face corner.

    Returns
    -------
    (m, 3) float64
        ``W[t, i]`` weights the edge opposite corner i, i.e. the edge
        (F[t, (i+1)%3], F[t, (i+2)%3]). Degenerate faces get 0.
    """
    W = np.zeros(F.shape, dtype=np.float64)
    for i in range(3):
        a = V[F[:, (i + 1) % 3]] - V[F[:, i]]
        b = V[F[:, (i + 2) % 3]] - V[F[:, i]]
        cr = np.linalg.norm(np.cross(a, b), axis=1)
        dot = np.einsum("ij,ij->i", a, b)
        W[:, i] = np.where(cr > 0, 0.5 * dot / np.where(cr > 0, cr, 1.0), 0.0)
    return W


def closest_rotations(S: np.ndarray) -> np.ndarray:
    """Closest rotations R = V U^T to a batch of S = U Sigma V^T (det fixed to +1).

    Parameters
    ----------
    S : (m, 3, 3) float64

    Returns
    -------
    (m, 3, 3) float64
    """
    U, _, Vt = np.linalg.svd(S)
    R = Vt.transpose(0, 2, 1) @ U.transpose(0, 2, 1)  # V U^T
    neg = np.linalg.det(R) < 0
    if neg.any():
        Vt2 = Vt[neg].copy()
        Vt2[:, 2, :] *= -1
        R[neg] = Vt2.transpose(0, 2, 1) @ U[neg].transpose(0, 2, 1)
    return R


def constrain_rotations(R: np.ndarray, n: np.ndarray, d: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Replace R_t by R*_t R_t where d . R_t n_t < 0 (Sec. 6.3).

    Parameters
    ----------
    R : (m, 3, 3) float64
    n : (m, 3) float64
        Rest unit normals.
    d : (3,) float64
        Unit fabrication direction.
    margin : float
        Target angle past the plane orthogonal to d (radians).

    Returns
    -------
    R : (m, 3, 3) float64
    constrained : (m,) bool
    """
    n2 = np.einsum("mij,mj->mi", R, n)
    s = n2 @ d
    bad = s < 0
    if not bad.any():
        return R, bad
    nb = n2[bad]
    axis = np.cross(nb, d)
    nrm = np.linalg.norm(axis, axis=1)
    # n' = -d exactly: any axis orthogonal to d
    fallback = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    axis = np.where(nrm[:, None] > 1e-12, axis / np.maximum(nrm, 1e-300)[:, None], fallback / np.linalg.norm(fallback))
    theta = np.arcsin(np.clip(-s[bad], -1.0, 1.0)) + margin
    K = np.zeros((len(axis), 3, 3))
    K[:, 0, 1], K[:, 0, 2] = -axis[:, 2], axis[:, 1]
    K[:, 1, 0], K[:, 1, 2] = axis[:, 2], -axis[:, 0]
    K[:, 2, 0], K[:, 2, 1] = -axis[:, 1], axis[:, 0]
    st, ct = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    Rstar = np.eye(3)[None] + st * K + (1 - ct) * (K @ K)
    R = R.copy()
    R[bad] = Rstar @ R[bad]
    return R, bad


class ArapSolver:
    """Precompute of the per-face ARAP system for one mesh and fixed set.

    Parameters
    ----------
    V : (n, 3) float64
        Rest vertices.
    F : (m, 3) int64
    fixed : (n,) bool
        Vertices held at their targets. If none is fixed, vertex 0 is, to
        remove the translation freedom.

    Notes
    -----
    The factorisation of the free-free block of the cotangent Laplacian is
    computed once here; :meth:`solve` reuses it every iteration.
    """

    def __init__(self, V: np.ndarray, F: np.ndarray, fixed: np.ndarray):
        self.V = np.asarray(V, dtype=np.float64)
        self.F = np.asarray(F, dtype=np.int64)
        n = len(V)
        fixed = np.asarray(fixed, dtype=bool).copy()
        if not fixed.any():
            fixed[self.F[0, 0]] = True
        used = np.zeros(n, dtype=bool)
        used[self.F] = True
        fixed |= ~used  # unreferenced vertices stay put
        self.fixed = fixed
        self.free = np.flatnonzero(~fixed)
        self.W = cotan_weights(self.V, self.F)
        # edges opposite corner i: (j, k) = (F[:, i+1], F[:, i+2])
        self.J = np.stack([self.F[:, (i + 1) % 3] for i in range(3)], 1)
        self.K = np.stack([self.F[:, (i + 2) % 3] for i in range(3)], 1)
        self.Erest = self.V[self.J] - self.V[self.K]  # (m, 3, 3): [t, edge, xyz]
        self.N, _ = face_normals_areas(self.V, self.F)
        w = self.W.ravel()
        j, k = self.J.ravel(), self.K.ravel()
        L = sp.coo_matrix(
            (np.concatenate([w, w, -w, -w]), (np.concatenate([j, k, j, k]), np.concatenate([j, k, k, j]))),
            shape=(n, n),
        ).tocsr()
        self.L = L
        fi = self.free
        self.L_ff = L[fi][:, fi].tocsc()
        self.L_fc = L[fi][:, np.flatnonzero(fixed)].tocsr()
        self.fixed_idx = np.flatnonzero(fixed)
        # tiny diagonal shift guards against free components that touch no fixed vertex
        reg = 1e-12 * (abs(self.L_ff.diagonal()).mean() if len(fi) else 1.0)
        self._lu = splu((self.L_ff + reg * sp.eye(len(fi), format="csc")).tocsc()) if len(fi) else None

    def energy(self, Vd: np.ndarray, R: np.ndarray) -> float:
        """Eq. 13 for deformed vertices Vd (n, 3) and rotations R (m, 3, 3)."""
        Ed = Vd[self.J] - Vd[self.K]
        res = Ed - self.Erest @ R.transpose(0, 2, 1)
        return float((self.W * (res**2).sum(-1)).sum())

    def local_step(self, Vd: np.ndarray) -> np.ndarray:
        """Closest rotation per face: (m, 3, 3)."""
        Ed = Vd[self.J] - Vd[self.K]
        S = (self.W[..., None] * self.Erest).transpose(0, 2, 1) @ Ed  # sum_e w e e'^T
        return closest_rotations(S)

    def global_step(self, R: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Solve for the free vertices given rotations; fixed ones at ``targets``."""
        n = len(self.V)
        rhs_e = (self.W[..., None] * (self.Erest @ R.transpose(0, 2, 1))).reshape(-1, 3)  # (3m, 3)
        b = np.stack(
            [np.bincount(self.J.ravel(), rhs_e[:, c], n) - np.bincount(self.K.ravel(), rhs_e[:, c], n) for c in range(3)],
            axis=1,
        )
        Vd = targets.copy()
        if self._lu is not None:
            rhs = b[self.free] - self.L_fc @ targets[self.fixed_idx]
            Vd[self.free] = self._lu.solve(rhs)
        return Vd

    def solve(
        self,
        direction: np.ndarray | None = None,
        targets: np.ndarray | None = None,
        options: ArapOptions = ArapOptions(),
    ) -> ArapResult:
        """Alternate local and global steps until the energy settles.

        Parameters
        ----------
        direction : (3,) float64, optional
            Fabrication direction; None gives plain (unconstrained) ARAP.
        targets : (n, 3) float64, optional
            Positions of the fixed vertices (rows of free vertices are
            ignored); default the rest positions.
        options : ArapOptions

        Returns
        -------
        ArapResult
        """
        targets = self.V.copy() if targets is None else np.asarray(targets, dtype=np.float64).copy()
        Vd = self.V.copy()
        Vd[self.fixed] = targets[self.fixed]
        d = None if direction is None else np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
        hist: list[float] = []
        constrained = np.zeros(len(self.F), dtype=bool)
        it = 0
        for it in range(1, options.max_iter + 1):
            R = self.local_step(Vd)
            if d is not None:
                R, constrained = constrain_rotations(R, self.N, d, options.margin)
            Vd = self.global_step(R, targets)
            # energy at the new vertices with the rotations that produced them
            e = self.energy(Vd, R)
            hist.append(e)
            if len(hist) > 1 and abs(hist[-2] - e) <= options.tol * max(hist[-2], 1e-30):
                break
            if e == 0.0:
                break
        return ArapResult(V=Vd, energy=hist, iterations=it, constrained=constrained)
