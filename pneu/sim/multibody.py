"""The 3-PUU as a constrained multibody in redundant coordinates (PLANT.md 3.3).

y = [q1, q2, q3, p_x, p_y, p_z]: q_i is the slider displacement along guide i from its top point A_i
(= the thesis's d_i, in m), p the platform centre. Three holonomic constraints, one per limb:

    phi_i(y) = |s_i|^2 - l^2,   s_i = p + b_i - a_i - q_i u_i                     (3.1, 3.3)

Mass matrix of sliders, platform and uniform slender rods with the exact rod kinetic energy
T_rod = (m_r/6)(|v_a|^2 + v_a.v_b + |v_b|^2) is constant (3.3), so there is no Coriolis term:

    M_qq = (m_s + m_r/3) I,   M_pp = (m_p + m_r) I,   M_{q_i,p} = (m_r/6) u_i^T

Accelerations come from the index-1 system M y'' = Q + Phi_y^T lambda, Phi_y y'' = gamma with Baumgarte
stabilisation; after every sub-step positions and velocities are projected back onto the constraint
manifold (M-weighted least change), which keeps |phi|/(2l) at round-off level. Nothing here uses the
controller's Jacobian inverse or its lumped M(q).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def mass_matrix(m_slider_kg, m_platform_kg, m_rod_kg, u) -> np.ndarray:
    """The constant 6x6 mass matrix (3.3). m_slider_kg: (3,), u: (3, 3) guide unit vectors."""
    m = np.zeros((6, 6))
    for i in range(3):
        m[i, i] = m_slider_kg[i] + m_rod_kg / 3.0
        m[i, 3:6] = m_rod_kg / 6.0 * u[i]
        m[3:6, i] = m_rod_kg / 6.0 * u[i]
    m[3:6, 3:6] += (m_platform_kg + m_rod_kg) * np.eye(3)
    return m


@njit(cache=True, inline="always")
def solve3(a, rhs, out):
    """out = a^-1 rhs for a 3x3 matrix by cofactors (the Schur complement here is SPD and well scaled)."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    inv = 1.0 / det
    i00 = c00 * inv
    i01 = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) * inv
    i02 = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) * inv
    i10 = c01 * inv
    i11 = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) * inv
    i12 = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) * inv
    i20 = c02 * inv
    i21 = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) * inv
    i22 = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) * inv
    r0, r1, r2 = rhs[0], rhs[1], rhs[2]
    out[0] = i00 * r0 + i01 * r1 + i02 * r2
    out[1] = i10 * r0 + i11 * r1 + i12 * r2
    out[2] = i20 * r0 + i21 * r1 + i22 * r2


@njit(cache=True, inline="always")
def jacobian_rows(x, ga, gb, gu, s, phi_y, phi):
    """Rod vectors s (3,3), constraint Jacobian Phi_y (3,6) and |s_i|^2 (3,) at the positions x[0:6]."""
    for i in range(3):
        q = x[i]
        sq = 0.0
        su = 0.0
        for k in range(3):
            s[i, k] = x[3 + k] + gb[i, k] - ga[i, k] - q * gu[i, k]
            sq += s[i, k] * s[i, k]
            su += s[i, k] * gu[i, k]
        for j in range(6):
            phi_y[i, j] = 0.0
        phi_y[i, i] = -2.0 * su
        for k in range(3):
            phi_y[i, 3 + k] = 2.0 * s[i, k]
        phi[i] = sq


@njit(cache=True, inline="always")
def schur(phi_y, minv, w, a3):
    """W = M^-1 Phi_y^T (6,3) and A = Phi_y W (3,3). Row i of Phi_y is non-zero only in column i and
    columns 3..5, which the loops use (a third of the work of the dense products)."""
    for r in range(6):
        for i in range(3):
            w[r, i] = (minv[r, i] * phi_y[i, i] + minv[r, 3] * phi_y[i, 3] + minv[r, 4] * phi_y[i, 4]
                       + minv[r, 5] * phi_y[i, 5])
    for i in range(3):
        for j in range(3):
            a3[i, j] = (phi_y[i, i] * w[i, j] + phi_y[i, 3] * w[3, j] + phi_y[i, 4] * w[4, j]
                        + phi_y[i, 5] * w[5, j])


class Scratch:
    """Preallocated work arrays of the multibody kernels (numba gets them as separate arguments)."""

    def __init__(self):
        self.s = np.zeros((3, 3))
        self.phi_y = np.zeros((3, 6))
        self.w = np.zeros((6, 3))
        self.a3 = np.zeros((3, 3))
        self.vec = np.zeros(16)

    def arrays(self):
        return self.s, self.phi_y, self.w, self.a3, self.vec


@njit(cache=True, inline="always")
def accelerations(x, gen_force, minv, ga, gb, gu, rod_m, omega, acc, lam, s, phi_y, w, a3, vec):
    """y'' (6,) and lambda (3,) for the state x (positions x[0:6], velocities x[6:12]) and forces Q (6,)."""
    phi = vec[0:3]
    rhs = vec[3:6]
    mq = vec[6:12]
    jacobian_rows(x, ga, gb, gu, s, phi_y, phi)
    schur(phi_y, minv, w, a3)
    l2 = rod_m * rod_m
    for r in range(6):
        acc_r = 0.0
        for c in range(6):
            acc_r += minv[r, c] * gen_force[c]
        mq[r] = acc_r
    for i in range(3):
        # s_i' = p' - q_i' u_i; gamma_i = -2|s_i'|^2 - 2 w phi_i' - w^2 phi_i (Baumgarte)
        sd2 = 0.0
        sds = 0.0
        for k in range(3):
            sdk = x[9 + k] - x[6 + i] * gu[i, k]
            sd2 += sdk * sdk
            sds += s[i, k] * sdk
        phidot = 2.0 * sds
        gamma = -2.0 * sd2 - 2.0 * omega * phidot - omega * omega * (phi[i] - l2)
        pm = phi_y[i, i] * mq[i] + phi_y[i, 3] * mq[3] + phi_y[i, 4] * mq[4] + phi_y[i, 5] * mq[5]
        rhs[i] = gamma - pm
    solve3(a3, rhs, lam)
    for r in range(6):
        acc[r] = mq[r] + w[r, 0] * lam[0] + w[r, 1] * lam[1] + w[r, 2] * lam[2]


@njit(cache=True, inline="always")
def project(x, minv, ga, gb, gu, rod_m, iterations, s, phi_y, w, a3, vec):
    """Move positions x[0:6] onto phi = 0 and velocities x[6:12] onto Phi_y v = 0 (least M-weighted change)."""
    phi = vec[0:3]
    rhs = vec[3:6]
    mu = vec[12:15]
    l2 = rod_m * rod_m
    for _ in range(iterations):
        jacobian_rows(x, ga, gb, gu, s, phi_y, phi)
        schur(phi_y, minv, w, a3)
        for i in range(3):
            rhs[i] = phi[i] - l2
        solve3(a3, rhs, mu)
        for r in range(6):
            x[r] -= w[r, 0] * mu[0] + w[r, 1] * mu[1] + w[r, 2] * mu[2]
    jacobian_rows(x, ga, gb, gu, s, phi_y, phi)
    schur(phi_y, minv, w, a3)
    for i in range(3):
        acc = 0.0
        for c in range(6):
            acc += phi_y[i, c] * x[6 + c]
        rhs[i] = acc
    solve3(a3, rhs, mu)
    for r in range(6):
        x[6 + r] -= w[r, 0] * mu[0] + w[r, 1] * mu[1] + w[r, 2] * mu[2]


@njit(cache=True)
def residual_m(x, ga, gb, gu, rod_m):
    """max_i | |s_i| - l | in m at the positions x[0:6]: the constraint residual as a length."""
    worst = 0.0
    for i in range(3):
        sq = 0.0
        for k in range(3):
            sk = x[3 + k] + gb[i, k] - ga[i, k] - x[i] * gu[i, k]
            sq += sk * sk
        e = abs(math.sqrt(sq) - rod_m)
        if e > worst:
            worst = e
    return worst
