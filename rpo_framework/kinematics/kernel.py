"""The compiled inner loop of the arm chains' numerical IK (numba).

:func:`fk` and :func:`jacobian` are the batched forward kinematics and Jacobians, and
:func:`dls` the batched damped least squares, of :class:`~rpo_framework.kinematics.chain.ArmChain`
for serial chains whose joints turn about their local z axes: forward kinematics,
geometric Jacobian, the damped step ``J^T (J J^T + lam^2 I)^-1 e`` (a 6x6 Cholesky solve),
the step limit and the joint limits, row by row in compiled loops. The same algorithm in
numpy costs about 65 microseconds of interpreter overhead per iteration however few the
rows; FeasibleMotion runs a few hundred iterations per check, so the loop is compiled.

The kernel is compiled on first use and cached on disk next to this file (``cache=True``),
so later processes load it in a fraction of a second.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _fk_row(O, base, tip, q, F, Tq):
    """Joint frames ``F`` (7, 4, 4) and the tip pose ``Tq`` (4, 4) of one chain at ``q``."""
    prev = base
    M = np.empty((4, 4))
    for i in range(7):
        c, s = math.cos(q[i]), math.sin(q[i])
        for r in range(4):
            M[r, 0] = c * O[i, r, 0] + s * O[i, r, 1]
            M[r, 1] = c * O[i, r, 1] - s * O[i, r, 0]
            M[r, 2] = O[i, r, 2]
            M[r, 3] = O[i, r, 3]
        for r in range(4):
            for k in range(4):
                F[i, r, k] = (prev[r, 0] * M[0, k] + prev[r, 1] * M[1, k] + prev[r, 2] * M[2, k]
                              + prev[r, 3] * M[3, k])
        prev = F[i]
    for r in range(4):
        for k in range(4):
            Tq[r, k] = prev[r, 0] * tip[0, k] + prev[r, 1] * tip[1, k] + prev[r, 2] * tip[2, k] + prev[r, 3] * tip[3, k]


@njit(cache=True)
def _jacobian_row(F, Tq, J):
    """Geometric Jacobian ``J`` (6, 7) of one chain from its joint frames ``F`` and tip pose
    ``Tq``: linear rows ``z_i x (p - p_i)``, angular rows ``z_i``."""
    px, py, pz = Tq[0, 3], Tq[1, 3], Tq[2, 3]
    for i in range(7):
        zx, zy, zz = F[i, 0, 2], F[i, 1, 2], F[i, 2, 2]
        dx, dy, dz = px - F[i, 0, 3], py - F[i, 1, 3], pz - F[i, 2, 3]
        J[0, i] = zy * dz - zz * dy
        J[1, i] = zz * dx - zx * dz
        J[2, i] = zx * dy - zy * dx
        J[3, i], J[4, i], J[5, i] = zx, zy, zz


@njit(cache=True)
def jacobian(O, base, tip, q):
    """Tip poses (B, 4, 4) and geometric Jacobians (B, 6, 7) of one chain at every row of
    ``q`` (B, 7)."""
    B = q.shape[0]
    F = np.empty((7, 4, 4))
    Tq = np.empty((B, 4, 4))
    J = np.empty((B, 6, 7))
    for b in range(B):
        _fk_row(O, base, tip, q[b], F, Tq[b])
        _jacobian_row(F, Tq[b], J[b])
    return Tq, J


@njit(cache=True)
def fk(O, base, tip, q):
    """FK of one chain at every row of ``q`` (B, 7): tip poses (B, 4, 4), joint origins and
    z axes in the world (B, 7, 3)."""
    B = q.shape[0]
    F = np.empty((7, 4, 4))
    Tq = np.empty((B, 4, 4))
    P = np.empty((B, 7, 3))
    Z = np.empty((B, 7, 3))
    for b in range(B):
        _fk_row(O, base, tip, q[b], F, Tq[b])
        for i in range(7):
            for r in range(3):
                P[b, i, r] = F[i, r, 3]
                Z[b, i, r] = F[i, r, 2]
    return Tq, P, Z


@njit(cache=True)
def dls(O, base, tip, lower, upper, chain, T, target, seeds, iters, patience, lam, tol_p, tol_r, max_step,
        stall_ratio, stall_iters):
    """Damped least squares from every row of ``seeds`` (B, 7).

    Row ``b`` uses chain ``chain[b]`` (``O`` (C, 7, 4, 4) joint origins, ``base``/``tip``
    (C, 4, 4), limits (C, 7)) and target ``T[target[b]]`` ((N, 4, 4)). A row is done when
    its tip is within ``tol_p`` (m) and ``tol_r`` (rad) of its target; once any row is,
    the others get at most ``patience`` more iterations (``iters`` in all). A row whose
    error (m + 0.1 m/rad) has not fallen below ``stall_ratio`` of its best for
    ``stall_iters`` iterations stops. Returns ``q`` (B, 7) and the done mask (B,).
    """
    B = seeds.shape[0]
    q = seeds.copy()
    done = np.zeros(B, np.bool_)
    halt = np.zeros(B, np.bool_)
    best = np.full(B, np.inf)
    since = np.zeros(B, np.int64)
    cos_tol = math.cos(tol_r)
    tol_p2 = tol_p * tol_p
    lam2 = lam * lam
    F = np.empty((B, 7, 4, 4))
    Tq = np.empty((B, 4, 4))
    cosv = np.empty(B)
    d2v = np.empty(B)
    Re = np.empty((B, 3, 3))
    e = np.empty(6)
    J = np.empty((6, 7))
    A = np.empty((6, 6))
    L = np.empty((6, 6))
    y = np.empty(6)
    dq = np.empty(7)
    left = iters
    for _ in range(iters + 1):
        any_done = False
        for b in range(B):
            ch, tg = chain[b], target[b]
            _fk_row(O[ch], base[ch], tip[ch], q[b], F[b], Tq[b])
            d2 = 0.0
            for r in range(3):
                d = T[tg, r, 3] - Tq[b, r, 3]
                d2 += d * d
            for r in range(3):  # Re = R_target R_q^T
                for k in range(3):
                    Re[b, r, k] = T[tg, r, 0] * Tq[b, k, 0] + T[tg, r, 1] * Tq[b, k, 1] + T[tg, r, 2] * Tq[b, k, 2]
            c = (Re[b, 0, 0] + Re[b, 1, 1] + Re[b, 2, 2] - 1.0) * 0.5
            c = min(1.0, max(-1.0, c))
            cosv[b], d2v[b] = c, d2
            if d2 < tol_p2 and c > cos_tol:
                done[b] = True
            if done[b]:
                any_done = True
        if left > patience and any_done:
            left = patience
        all_halt = True
        for b in range(B):
            err = math.sqrt(d2v[b]) + 0.1 * math.acos(cosv[b])
            if err < stall_ratio * best[b]:
                best[b] = err
                since[b] = 0
            else:
                since[b] += 1
            halt[b] = done[b] or since[b] >= stall_iters
            all_halt = all_halt and halt[b]
        if left <= 0 or all_halt:
            break
        left -= 1
        for b in range(B):
            if halt[b]:
                continue
            ch, tg = chain[b], target[b]
            for r in range(3):
                e[r] = T[tg, r, 3] - Tq[b, r, 3]
            c = cosv[b]
            ang = math.acos(c)
            R = Re[b]
            if ang > math.pi - 1e-3:  # axis of a half-turn from the symmetric part
                S = (R + R.T) / 2.0
                w, V = np.linalg.eigh(S)
                for r in range(3):
                    e[3 + r] = V[r, 2] * ang
            else:
                sn = math.sqrt(1.0 - c * c)
                f = ang / (2.0 * sn) if sn > 1e-6 else 0.5
                e[3] = (R[2, 1] - R[1, 2]) * f
                e[4] = (R[0, 2] - R[2, 0]) * f
                e[5] = (R[1, 0] - R[0, 1]) * f
            _jacobian_row(F[b], Tq[b], J)
            for r in range(6):
                for k in range(r + 1):
                    s = 0.0
                    for i in range(7):
                        s += J[r, i] * J[k, i]
                    A[r, k] = s
                A[r, r] += lam2
            for r in range(6):  # Cholesky A = L L^T, then L L^T x = e
                for k in range(r + 1):
                    s = A[r, k]
                    for m in range(k):
                        s -= L[r, m] * L[k, m]
                    L[r, k] = math.sqrt(s) if r == k else s / L[k, k]
            for r in range(6):
                s = e[r]
                for m in range(r):
                    s -= L[r, m] * y[m]
                y[r] = s / L[r, r]
            for r in range(5, -1, -1):
                s = y[r]
                for m in range(r + 1, 6):
                    s -= L[m, r] * y[m]
                y[r] = s / L[r, r]
            mx = 0.0
            for i in range(7):
                s = 0.0
                for r in range(6):
                    s += J[r, i] * y[r]
                dq[i] = s
                mx = max(mx, abs(s))
            scale = min(1.0, max_step / max(mx, 1e-12))
            for i in range(7):
                v = q[b, i] + dq[i] * scale
                q[b, i] = max(lower[ch, i], min(upper[ch, i], v))
    return q, done
