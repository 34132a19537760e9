"""Constrained per-face as-rigid-as-possible deformation (Herholz et al. 2015, Sec. 6).

Energy (Eq. 13), per face t with rest edges e_jk = v_j - v_k and cotangent
weights w_jk^t (half the cotangent of the angle opposite edge jk in t):

    E(V', R) = sum_t sum_{jk in t} w_jk^t || (v'_j - v'_k) - R_t e_jk ||^2

minimised by alternation: the global step solves the cotangent Laplacian
system for the free vertices (factorised once in the constructor); the local
step sets R_t to the closest rotation of S_t = sum_jk w_jk e_jk e'_jk^T
(Eq. 10-11) and, where the rotated rest normal would face away from the
fabrication direction (d . R_t n_t < 0), replaces it by R*_t R_t, the
shortest rotation turning R_t n_t into the plane orthogonal to d (Sec. 6.3,
Eq. 15), pushed a small margin past it.

The solver's local step is one fused numba kernel over faces (parallel): it
builds S_t, extracts the rotation by the quaternion iteration of Mueller et
al. 2016 ("A robust method to extract the rotational part of
deformations"), warm-started from the previous iteration's rotation, and
applies the constraint. The SVD formulation (:func:`closest_rotations`,
:func:`constrain_rotations`) stays as the vectorised reference the tests
compare it with.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba as nb
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from segment.geometry import face_normals_areas
from segment.parallel import in_worker, serial_twin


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
    rotation_iterations : int
        Cap of the per-face quaternion iterations of the rotation extraction
        (default 40; warm-started, it usually stops after 1-3).
    """

    max_iter: int = 30
    tol: float = 1e-5
    margin: float = 0.02
    rotation_iterations: int = 40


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


ROT_TOL = 1e-9  # radians: stop the per-face rotation iteration below this step


@nb.njit(cache=True, inline="always")
def _quat_to_rot(q0, q1, q2, q3, R, t):
    R[t, 0, 0] = 1 - 2 * (q2 * q2 + q3 * q3)
    R[t, 0, 1] = 2 * (q1 * q2 - q0 * q3)
    R[t, 0, 2] = 2 * (q1 * q3 + q0 * q2)
    R[t, 1, 0] = 2 * (q1 * q2 + q0 * q3)
    R[t, 1, 1] = 1 - 2 * (q1 * q1 + q3 * q3)
    R[t, 1, 2] = 2 * (q2 * q3 - q0 * q1)
    R[t, 2, 0] = 2 * (q1 * q3 - q0 * q2)
    R[t, 2, 1] = 2 * (q2 * q3 + q0 * q1)
    R[t, 2, 2] = 1 - 2 * (q1 * q1 + q2 * q2)


@nb.njit(parallel=True, cache=True)
def _local_kernel(Vd, J, K, W, Erest, N, d, use_d, margin, max_rot_iter, Q, R, constrained):
    """Fused local step: S_t, rotation by quaternion iteration (warm start Q), constraint.

    Parameters
    ----------
    Vd : (n, 3) float64
        Current deformed vertices.
    J, K : (m, 3) int64
        Edge endpoints opposite each corner; W : (m, 3) float64 their weights.
    Erest : (m, 3, 3) float64
        Rest edges [face, edge, xyz].
    N : (m, 3) float64
        Rest unit normals.
    d : (3,) float64, use_d : bool
        Fabrication direction and whether to constrain.
    margin : float
    max_rot_iter : int
    Q : (m, 4) float64
        Unit quaternions (w, x, y, z), warm start; updated in place.
    R : (m, 3, 3) float64
        Output rotations.
    constrained : (m,) bool
        Output: faces whose rotation was constrained.

    Notes
    -----
    No heap allocation per face: everything is scalar locals.
    """
    m = J.shape[0]
    for t in nb.prange(m):
        # A = sum_e w e' e^T (deformed times rest^T); the rotation maximises tr(R^T A)
        a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
        for i in range(3):
            w = W[t, i]
            j, k = J[t, i], K[t, i]
            e0 = w * (Vd[j, 0] - Vd[k, 0])
            e1 = w * (Vd[j, 1] - Vd[k, 1])
            e2 = w * (Vd[j, 2] - Vd[k, 2])
            r0, r1, r2 = Erest[t, i, 0], Erest[t, i, 1], Erest[t, i, 2]
            a00 += e0 * r0
            a01 += e0 * r1
            a02 += e0 * r2
            a10 += e1 * r0
            a11 += e1 * r1
            a12 += e1 * r2
            a20 += e2 * r0
            a21 += e2 * r1
            a22 += e2 * r2
        # A has rank 2 for a triangle; adding s n' n^T (deformed normal times rest
        # normal) keeps the maximiser (it already maps n to n') and makes every
        # axis converge at a similar rate.
        u0 = Vd[J[t, 1], 0] - Vd[K[t, 1], 0]
        u1 = Vd[J[t, 1], 1] - Vd[K[t, 1], 1]
        u2 = Vd[J[t, 1], 2] - Vd[K[t, 1], 2]
        v0 = Vd[J[t, 2], 0] - Vd[K[t, 2], 0]
        v1 = Vd[J[t, 2], 1] - Vd[K[t, 2], 1]
        v2 = Vd[J[t, 2], 2] - Vd[K[t, 2], 2]
        c0, c1, c2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
        cn = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        if cn > 0:
            sc = (
                np.sqrt(
                    0.5
                    * (
                        a00 * a00
                        + a01 * a01
                        + a02 * a02
                        + a10 * a10
                        + a11 * a11
                        + a12 * a12
                        + a20 * a20
                        + a21 * a21
                        + a22 * a22
                    )
                )
                / cn
            )
            # (v2 - v0) x (v0 - v1) = (v1 - v0) x (v2 - v0): the same orientation as N
            c0, c1, c2 = sc * c0, sc * c1, sc * c2
            n0, n1, n2 = N[t, 0], N[t, 1], N[t, 2]
            a00 += c0 * n0
            a01 += c0 * n1
            a02 += c0 * n2
            a10 += c1 * n0
            a11 += c1 * n1
            a12 += c1 * n2
            a20 += c2 * n0
            a21 += c2 * n1
            a22 += c2 * n2
        q0, q1, q2, q3 = Q[t, 0], Q[t, 1], Q[t, 2], Q[t, 3]
        for _ in range(max_rot_iter):
            # rotation columns c0, c1, c2 of R(q)
            x00 = 1 - 2 * (q2 * q2 + q3 * q3)
            x10 = 2 * (q1 * q2 + q0 * q3)
            x20 = 2 * (q1 * q3 - q0 * q2)
            x01 = 2 * (q1 * q2 - q0 * q3)
            x11 = 1 - 2 * (q1 * q1 + q3 * q3)
            x21 = 2 * (q2 * q3 + q0 * q1)
            x02 = 2 * (q1 * q3 + q0 * q2)
            x12 = 2 * (q2 * q3 - q0 * q1)
            x22 = 1 - 2 * (q1 * q1 + q2 * q2)
            # M = A R^T; gradient g = vee(M - M^T) (= sum_c r_c x a_c), Hessian
            # H = tr(M) I - sym(M). Newton step H^-1 g where H is positive
            # definite (always near the optimum), else the step g / |tr M| of
            # Mueller et al.; either way q <- exp(omega) q.
            m00 = a00 * x00 + a01 * x01 + a02 * x02
            m01 = a00 * x10 + a01 * x11 + a02 * x12
            m02 = a00 * x20 + a01 * x21 + a02 * x22
            m10 = a10 * x00 + a11 * x01 + a12 * x02
            m11 = a10 * x10 + a11 * x11 + a12 * x12
            m12 = a10 * x20 + a11 * x21 + a12 * x22
            m20 = a20 * x00 + a21 * x01 + a22 * x02
            m21 = a20 * x10 + a21 * x11 + a22 * x12
            m22 = a20 * x20 + a21 * x21 + a22 * x22
            gx, gy, gz = m21 - m12, m02 - m20, m10 - m01
            tr = m00 + m11 + m22
            h00, h11, h22 = tr - m00, tr - m11, tr - m22
            h01, h02, h12 = -0.5 * (m01 + m10), -0.5 * (m02 + m20), -0.5 * (m12 + m21)
            # Cramer's rule via the adjugate of the symmetric H
            c00 = h11 * h22 - h12 * h12
            c01 = h02 * h12 - h01 * h22
            c02 = h01 * h12 - h02 * h11
            det = h00 * c00 + h01 * c01 + h02 * c02
            scale = abs(tr) + 1e-300
            if h00 > 0 and h00 * h11 - h01 * h01 > 0 and det > 1e-12 * scale * scale * scale:
                c11 = h00 * h22 - h02 * h02
                c12 = h01 * h02 - h00 * h12
                c22 = h00 * h11 - h01 * h01
                ox = (c00 * gx + c01 * gy + c02 * gz) / det
                oy = (c01 * gx + c11 * gy + c12 * gz) / det
                oz = (c02 * gx + c12 * gy + c22 * gz) / det
            else:
                ox, oy, oz = gx / scale, gy / scale, gz / scale
            wn = np.sqrt(ox * ox + oy * oy + oz * oz)
            if wn > 1.0:  # trust region: at most one radian per step
                ox, oy, oz, wn = ox / wn, oy / wn, oz / wn, 1.0
            if wn < ROT_TOL:
                break
            h = 0.5 * wn
            sh = np.sin(h) / wn
            p0, p1, p2, p3 = np.cos(h), ox * sh, oy * sh, oz * sh
            n0 = p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3
            n1 = p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2
            n2 = p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1
            n3 = p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0
            nn = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
            q0, q1, q2, q3 = n0 / nn, n1 / nn, n2 / nn, n3 / nn
        Q[t, 0], Q[t, 1], Q[t, 2], Q[t, 3] = q0, q1, q2, q3
        _quat_to_rot(q0, q1, q2, q3, R, t)
        constrained[t] = False
        if use_d:
            nx = R[t, 0, 0] * N[t, 0] + R[t, 0, 1] * N[t, 1] + R[t, 0, 2] * N[t, 2]
            ny = R[t, 1, 0] * N[t, 0] + R[t, 1, 1] * N[t, 1] + R[t, 1, 2] * N[t, 2]
            nz = R[t, 2, 0] * N[t, 0] + R[t, 2, 1] * N[t, 1] + R[t, 2, 2] * N[t, 2]
            s = nx * d[0] + ny * d[1] + nz * d[2]
            if s < 0:
                constrained[t] = True
                # axis k = n' x d (unit); n' = -d exactly: any axis orthogonal to d
                kx, ky, kz = ny * d[2] - nz * d[1], nz * d[0] - nx * d[2], nx * d[1] - ny * d[0]
                kn = np.sqrt(kx * kx + ky * ky + kz * kz)
                if kn <= 1e-12:
                    if abs(d[0]) < 0.9:
                        kx, ky, kz = 0.0, d[2], -d[1]
                    else:
                        kx, ky, kz = -d[2], 0.0, d[0]
                    kn = np.sqrt(kx * kx + ky * ky + kz * kz)
                kx, ky, kz = kx / kn, ky / kn, kz / kn
                th = np.arcsin(min(1.0, -s)) + margin
                # R* as a quaternion (cos th/2, sin th/2 k); R <- R* R, i.e. q <- r q
                hs = np.sin(0.5 * th)
                r0, r1, r2, r3 = np.cos(0.5 * th), kx * hs, ky * hs, kz * hs
                c0 = r0 * q0 - r1 * q1 - r2 * q2 - r3 * q3
                c1 = r0 * q1 + r1 * q0 + r2 * q3 - r3 * q2
                c2 = r0 * q2 - r1 * q3 + r2 * q0 + r3 * q1
                c3 = r0 * q3 + r1 * q2 - r2 * q1 + r3 * q0
                _quat_to_rot(c0, c1, c2, c3, R, t)


@nb.njit(parallel=True, cache=True)
def _energy_kernel(Vd, J, K, W, Erest, R):
    m = J.shape[0]
    out = np.zeros(m)
    for t in nb.prange(m):
        acc = 0.0
        for i in range(3):
            j, k = J[t, i], K[t, i]
            for a in range(3):
                r = Vd[j, a] - Vd[k, a]
                for b in range(3):
                    r -= R[t, a, b] * Erest[t, i, b]
                acc += W[t, i] * r * r
        out[t] = acc
    return out


_local_kernel_serial = serial_twin(_local_kernel)
_energy_kernel_serial = serial_twin(_energy_kernel)


@nb.njit(cache=True)
def _rhs_kernel(R, W, Erest, J, K, n):
    """b_v = sum over edges (v = j: +, v = k: -) of w R e; sequential scatter."""
    b = np.zeros((n, 3))
    m = J.shape[0]
    for t in range(m):
        for i in range(3):
            w = W[t, i]
            j, k = J[t, i], K[t, i]
            for a in range(3):
                v = w * (R[t, a, 0] * Erest[t, i, 0] + R[t, a, 1] * Erest[t, i, 1] + R[t, a, 2] * Erest[t, i, 2])
                b[j, a] += v
                b[k, a] -= v
    return b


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
        # symmetric matrix: a symmetric fill-reducing ordering (MMD on A^T + A)
        # gives sparser factors, hence faster solves, than the default COLAMD
        self._lu = (
            splu(
                (self.L_ff + reg * sp.eye(len(fi), format="csc")).tocsc(),
                permc_spec="MMD_AT_PLUS_A",
                options={"SymmetricMode": True},
            )
            if len(fi)
            else None
        )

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
            [
                np.bincount(self.J.ravel(), rhs_e[:, c], n) - np.bincount(self.K.ravel(), rhs_e[:, c], n)
                for c in range(3)
            ],
            axis=1,
        )
        Vd = targets.copy()
        if self._lu is not None:
            rhs = b[self.free] - self.L_fc @ targets[self.fixed_idx]
            Vd[self.free] = self._lu.solve(rhs)
        return Vd

    def global_step_fast(self, R: np.ndarray, targets: np.ndarray, fixed_term: np.ndarray | None = None) -> np.ndarray:
        """:meth:`global_step` with the right-hand side assembled by a numba scatter."""
        b = _rhs_kernel(R, self.W, self.Erest, self.J, self.K, len(self.V))
        Vd = targets.copy()
        if self._lu is not None:
            if fixed_term is None:
                fixed_term = self.L_fc @ targets[self.fixed_idx]
            Vd[self.free] = self._lu.solve(b[self.free] - fixed_term)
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
        m = len(self.F)
        constrained = np.zeros(m, dtype=bool)
        Q = np.zeros((m, 4))
        Q[:, 0] = 1.0  # warm start of the rotation extraction: identity, then the previous iterate
        R = np.empty((m, 3, 3))
        dd = np.zeros(3) if d is None else d
        fixed_term = self.L_fc @ targets[self.fixed_idx] if self._lu is not None else None
        it = 0
        serial = in_worker()  # a forked worker: numba's OpenMP threads are not fork-safe
        local, energy = (_local_kernel_serial, _energy_kernel_serial) if serial else (_local_kernel, _energy_kernel)
        for it in range(1, options.max_iter + 1):  # noqa: B007 (the count is reported after the loop)
            local(
                Vd,
                self.J,
                self.K,
                self.W,
                self.Erest,
                self.N,
                dd,
                d is not None,
                options.margin,
                options.rotation_iterations,
                Q,
                R,
                constrained,
            )
            Vd = self.global_step_fast(R, targets, fixed_term)
            # energy at the new vertices with the rotations that produced them
            e = float(energy(Vd, self.J, self.K, self.W, self.Erest, R).sum())  # numpy's sum: the same either way
            hist.append(e)
            if len(hist) > 1 and abs(hist[-2] - e) <= options.tol * max(hist[-2], 1e-30):
                break
            if e == 0.0:
                break
        return ArapResult(V=Vd, energy=hist, iterations=it, constrained=constrained)
