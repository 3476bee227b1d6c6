r"""Compiled kernels (numba, ``cache=True``) for the geometrical model.

State :math:`u = (x, y, \theta)` in the regular Cartesian form of the model (seed eq. 5
rewritten with :math:`\mathbf r = (x, y)`; lengths in units of :math:`R_c`, arc length
:math:`s = U_c t`):

.. math::

    x' = \cos\theta + v, \qquad y' = \sin\theta, \qquad
    \theta' = \kappa\big(r, \theta - \psi\big), \quad r = |\mathbf r|,\ \psi = \operatorname{atan2}(y, x).

The right-hand side is continuous at :math:`r = 0` (every law vanishes there) but its
Jacobian is not: :math:`\partial\kappa/\partial x, \partial\kappa/\partial y = O(r^{-1/2})`
for the seed law. The singularity is integrable along an orbit crossing the axis, so the
monodromy matrix stays finite; the integrators below are fixed-step classical RK4, whose
order drops near such a crossing (see :mod:`solver.gm.orbits`, which measures it).

The variational system is written in the scaled time :math:`\tau = s/T \in [0, 1]` so that
one fixed mesh of ``N`` steps gives a map that is smooth in the period ``T`` and in ``v``:
:math:`u_\tau = T f`, :math:`Y_\tau = T J Y`, :math:`(u_T)_\tau = f + T J u_T`,
:math:`(u_v)_\tau = T (J u_v + \partial_v f)` with :math:`\partial_v f = e_x`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

_JIT = dict(cache=True, nogil=True, fastmath=False)


@njit(**_JIT)
def kappa3(code, kp, r, phi):
    """kappa(r, phi) and its partials (dkappa/dr, dkappa/dphi); dkappa/dr = 0 at r = 0."""
    if code == 0:
        b = kp[0]
        c = math.cos(phi)
        s = math.sin(phi)
        d = 1.0 - b * c
        A = b * b * c / d
        Ap = -b * b * s / (d * d)
        sr = math.sqrt(r)
        k = sr * (1.0 + A * r) * s
        kr = 0.0
        if r > 0.0:
            kr = (1.0 + A * r) * s / (2.0 * sr) + sr * A * s
        kph = sr * (Ap * r * s + (1.0 + A * r) * c)
        return k, kr, kph
    ne = int(kp[0])
    nf = int(kp[1])
    ia = 2 + ne
    ib = ia + ne * (nf + 1)
    k = 0.0
    kr = 0.0
    kph = 0.0
    for i in range(ne):
        p = kp[2 + i]
        g = 0.0
        gp = 0.0
        for n in range(nf + 1):
            an = kp[ia + i * (nf + 1) + n]
            bn = kp[ib + i * (nf + 1) + n]
            cn = math.cos(n * phi)
            sn = math.sin(n * phi)
            g += an * cn + bn * sn
            gp += n * (bn * cn - an * sn)
        rp = r ** p
        k += rp * g
        kph += rp * gp
        if r > 0.0:
            kr += p * r ** (p - 1.0) * g
    return k, kr, kph


@njit(**_JIT)
def kappa_array(code, kp, r, phi, out):
    """Vectorised :func:`kappa3` into out[0:3, :]."""
    for j in range(r.size):
        k, kr, kph = kappa3(code, kp, r[j], phi[j])
        out[0, j] = k
        out[1, j] = kr
        out[2, j] = kph


@njit(**_JIT)
def rhs(u, v, code, kp, f):
    """Cartesian right-hand side f(u) into f."""
    x = u[0]
    y = u[1]
    th = u[2]
    r = math.sqrt(x * x + y * y)
    psi = math.atan2(y, x)
    k, kr, kph = kappa3(code, kp, r, th - psi)
    f[0] = math.cos(th) + v
    f[1] = math.sin(th)
    f[2] = k


@njit(**_JIT)
def rhs_jac(u, v, code, kp, f, J):
    """Right-hand side and its Jacobian (J[i, j] = df_i/du_j)."""
    x = u[0]
    y = u[1]
    th = u[2]
    r2 = x * x + y * y
    r = math.sqrt(r2)
    psi = math.atan2(y, x)
    k, kr, kph = kappa3(code, kp, r, th - psi)
    c = math.cos(th)
    s = math.sin(th)
    f[0] = c + v
    f[1] = s
    f[2] = k
    for i in range(3):
        for j in range(3):
            J[i, j] = 0.0
    J[0, 2] = -s
    J[1, 2] = c
    if r2 > 0.0:
        # phi = theta - atan2(y, x): dphi/dx = y/r^2, dphi/dy = -x/r^2
        J[2, 0] = kr * x / r + kph * y / r2
        J[2, 1] = kr * y / r - kph * x / r2
    J[2, 2] = kph


@njit(**_JIT)
def _var_rhs(z, T, v, code, kp, out, f, J):
    rhs_jac(z[0:3], v, code, kp, f, J)
    for i in range(3):
        out[i] = T * f[i]
    # Y' = T J Y (row-major Y in z[3:12])
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for m in range(3):
                acc += J[i, m] * z[3 + 3 * m + j]
            out[3 + 3 * i + j] = T * acc
    for i in range(3):
        aT = 0.0
        av = 0.0
        for m in range(3):
            aT += J[i, m] * z[12 + m]
            av += J[i, m] * z[15 + m]
        out[12 + i] = f[i] + T * aT
        out[15 + i] = T * av
    out[15] += T  # d f / d v = e_x


@njit(**_JIT)
def flow_var_mesh(u0, T, v, dtau, code, kp, traj):
    """Integrate the state and its variational system over tau in [0, 1] with RK4 steps dtau.

    ``dtau`` (summing to 1) is a fixed mesh in the scaled time tau = s/T: uniform, or graded
    towards the passages near r = 0 (:func:`solver.gm.orbits.make_mesh`). A mesh fixed in
    tau keeps the discrete map smooth in T and v.

    Returns a vector z of 18 entries: u(1) (3), the monodromy Y = du(1)/du0 (9, row-major),
    du(1)/dT (3), du(1)/dv (3). If ``traj`` has len(dtau) + 1 rows the states are stored.
    """
    n = 18
    N = dtau.size
    z = np.zeros(n)
    z[0:3] = u0
    z[3] = 1.0
    z[7] = 1.0
    z[11] = 1.0
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    w = np.empty(n)
    f = np.empty(3)
    J = np.empty((3, 3))
    store = traj.shape[0] == N + 1
    if store:
        traj[0, :] = z[0:3]
    for step in range(N):
        h = dtau[step]
        _var_rhs(z, T, v, code, kp, k1, f, J)
        for i in range(n):
            w[i] = z[i] + 0.5 * h * k1[i]
        _var_rhs(w, T, v, code, kp, k2, f, J)
        for i in range(n):
            w[i] = z[i] + 0.5 * h * k2[i]
        _var_rhs(w, T, v, code, kp, k3, f, J)
        for i in range(n):
            w[i] = z[i] + h * k3[i]
        _var_rhs(w, T, v, code, kp, k4, f, J)
        for i in range(n):
            z[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if store:
            traj[step + 1, :] = z[0:3]
    return z


@njit(**_JIT)
def flow_var(u0, T, v, N, code, kp, traj):
    """:func:`flow_var_mesh` on the uniform mesh of N steps."""
    return flow_var_mesh(u0, T, v, np.full(N, 1.0 / N), code, kp, traj)


@njit(**_JIT)
def _rk4_step(u, v, h, code, kp, k1, k2, k3, k4, w, out):
    rhs(u, v, code, kp, k1)
    for i in range(3):
        w[i] = u[i] + 0.5 * h * k1[i]
    rhs(w, v, code, kp, k2)
    for i in range(3):
        w[i] = u[i] + 0.5 * h * k2[i]
    rhs(w, v, code, kp, k3)
    for i in range(3):
        w[i] = u[i] + h * k3[i]
    rhs(w, v, code, kp, k4)
    for i in range(3):
        out[i] = u[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(**_JIT)
def integrate(u0, v, h, nsteps, code, kp, ysec, events, traj):
    """Integrate with fixed RK4 steps of size h; record upward crossings of y = ysec.

    Each crossing is located on the cubic Hermite interpolant of the step (order h^4,
    matching RK4) and stored as a row (s, x, y, theta) of ``events``. If ``traj`` has
    ``nsteps + 1`` rows the states are stored in it.

    Returns:
        (final state, number of crossings recorded, sum of y, sum of y^2 over the steps).
    """
    u = u0.copy()
    un = np.empty(3)
    k1 = np.empty(3)
    k2 = np.empty(3)
    k3 = np.empty(3)
    k4 = np.empty(3)
    w = np.empty(3)
    f0 = np.empty(3)
    f1 = np.empty(3)
    nev = 0
    maxev = events.shape[0]
    store = traj.shape[0] == nsteps + 1
    if store:
        traj[0, :] = u
    sy = 0.0
    syy = 0.0
    for step in range(nsteps):
        _rk4_step(u, v, h, code, kp, k1, k2, k3, k4, w, un)
        sy += un[1]
        syy += un[1] * un[1]
        g0 = u[1] - ysec
        g1 = un[1] - ysec
        if g0 < 0.0 and g1 >= 0.0 and nev < maxev:
            f0[:] = k1
            rhs(un, v, code, kp, f1)
            t = g0 / (g0 - g1)
            for _ in range(8):
                # cubic Hermite basis on [0, 1]
                t2 = t * t
                t3 = t2 * t
                h00 = 2 * t3 - 3 * t2 + 1
                h10 = t3 - 2 * t2 + t
                h01 = -2 * t3 + 3 * t2
                h11 = t3 - t2
                g = h00 * u[1] + h10 * h * f0[1] + h01 * un[1] + h11 * h * f1[1] - ysec
                dg = ((6 * t2 - 6 * t) * u[1] + (3 * t2 - 4 * t + 1) * h * f0[1]
                      + (-6 * t2 + 6 * t) * un[1] + (3 * t2 - 2 * t) * h * f1[1])
                if dg == 0.0:
                    break
                dt = g / dg
                t -= dt
                if t < 0.0:
                    t = 0.0
                if t > 1.0:
                    t = 1.0
                if abs(dt) < 1e-15:
                    break
            t2 = t * t
            t3 = t2 * t
            h00 = 2 * t3 - 3 * t2 + 1
            h10 = t3 - 2 * t2 + t
            h01 = -2 * t3 + 3 * t2
            h11 = t3 - t2
            events[nev, 0] = (step + t) * h
            for i in range(3):
                events[nev, 1 + i] = h00 * u[i] + h10 * h * f0[i] + h01 * un[i] + h11 * h * f1[i]
            nev += 1
        u[:] = un
        if store:
            traj[step + 1, :] = u
    return u, nev, sy, syy
