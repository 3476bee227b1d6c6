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

from solver.gm.jit import JIT as _JIT


@njit(**_JIT)
def _seed3(b, r, ir, c, s):
    """The seed's law and its partials at (r, phi) given c = cos(phi), s = sin(phi).

    ``ir`` is 1/r (0 at r = 0). Two divisions only (1/r, 1/(1 - b cos phi)): the
    integrators spend most of their time on this chain of dependent operations.
    """
    idd = 1.0 / (1.0 - b * c)
    A = b * b * c * idd
    Ap = -b * b * s * idd * idd
    sr = math.sqrt(r)
    g = 1.0 + A * r
    k = sr * g * s
    # d/dr of sqrt(r) g: g/(2 sqrt r) = g sqrt(r)/(2 r); 0 at r = 0 (ir = 0)
    kr = (0.5 * g * ir + A) * sr * s
    kph = sr * (Ap * r * s + g * c)
    return k, kr, kph


@njit(**_JIT)
def kappa3(code, kp, r, phi):
    """kappa(r, phi) and its partials (dkappa/dr, dkappa/dphi); dkappa/dr = 0 at r = 0."""
    if code == 0:
        return _seed3(kp[0], r, 1.0 / r if r > 0.0 else 0.0, math.cos(phi), math.sin(phi))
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
def _curv(code, kp, x, y, th, c, s):
    """kappa, dkappa/dr, dkappa/dphi at the state (x, y, theta), c = cos(theta), s = sin(theta).

    Also returns 1/r (0 at r = 0) and (cos psi, sin psi) = (x, y)/r. For the seed's law
    cos(phi) and sin(phi) follow from the angle-difference formulas, so that no atan2 and
    no second sine/cosine pair is evaluated (the hot path of every integrator); at r = 0
    the law and its partials vanish whatever psi is, and psi = 0 is taken.
    """
    r = math.sqrt(x * x + y * y)
    ir = 0.0
    cp = 1.0
    sp = 0.0
    if r > 0.0:
        ir = 1.0 / r
        cp = x * ir
        sp = y * ir
    if code == 0:
        k, kr, kph = _seed3(kp[0], r, ir, c * cp + s * sp, s * cp - c * sp)
    else:
        k, kr, kph = kappa3(code, kp, r, th - math.atan2(y, x))
    return k, kr, kph, ir, cp, sp


@njit(**_JIT)
def _jac_row(kr, kph, ir, cp, sp):
    """dkappa/dx, dkappa/dy from the polar partials (cp, sp = cos psi, sin psi, ir = 1/r).

    With phi = theta - atan2(y, x): dphi/dx = sin(psi)/r, dphi/dy = -cos(psi)/r. At r = 0
    (ir = 0) both are taken as 0, like dkappa/dr (the Jacobian is O(r^-1/2) there).
    """
    return kr * cp + kph * sp * ir, kr * sp - kph * cp * ir


@njit(**_JIT)
def _rhs_cs(u, c, s, v, code, kp, f):
    """Right-hand side f(u) into f, with c, s = cos, sin of u[2] given."""
    k = _curv(code, kp, u[0], u[1], u[2], c, s)[0]
    f[0] = c + v
    f[1] = s
    f[2] = k


@njit(**_JIT)
def rhs(u, v, code, kp, f):
    """Cartesian right-hand side f(u) into f."""
    _rhs_cs(u, math.cos(u[2]), math.sin(u[2]), v, code, kp, f)


@njit(**_JIT)
def _turn(c, s, th, d):
    """The cosine and sine of th + d from c = cos(th), s = sin(th).

    The RK4 stages differ from the step's start by small angles d, whose sine and cosine
    are their Taylor series (error below 1e-17 for |d| < 0.25); this replaces three of
    the four sin/cos pairs per step, which dominate the cost of a step. Larger angles
    (never met with the meshes used) go to the library functions.
    """
    if abs(d) > 0.25:
        return math.cos(th + d), math.sin(th + d)
    # Horner in d^2 with the Taylor coefficients (products only: a division by a
    # constant is not turned into a product by the compiler, and costs as much as sin)
    d2 = d * d
    sd = d * (1.0 + d2 * (-1.6666666666666666e-01 + d2 * (8.3333333333333333e-03 + d2 * (
        -1.9841269841269841e-04 + d2 * (2.7557319223985891e-06 + d2 * -2.5052108385441719e-08)))))
    cd = 1.0 + d2 * (-0.5 + d2 * (4.1666666666666667e-02 + d2 * (-1.3888888888888889e-03 + d2 * (
        2.4801587301587302e-05 + d2 * (-2.7557319223985891e-07 + d2 * 2.0876756987868099e-09)))))
    return c * cd - s * sd, s * cd + c * sd


@njit(**_JIT)
def rhs_jac(u, v, code, kp, f, J):
    """Right-hand side and its Jacobian (J[i, j] = df_i/du_j)."""
    c = math.cos(u[2])
    s = math.sin(u[2])
    k, kr, kph, ir, cp, sp = _curv(code, kp, u[0], u[1], u[2], c, s)
    f[0] = c + v
    f[1] = s
    f[2] = k
    for i in range(3):
        for j in range(3):
            J[i, j] = 0.0
    J[0, 2] = -s
    J[1, 2] = c
    J[2, 0], J[2, 1] = _jac_row(kr, kph, ir, cp, sp)
    J[2, 2] = kph


#: layout of the variational state: u (3), then the 3x5 sensitivity matrix W, row-major,
#: whose columns are du/du0 (3), du/dT and du/dv
NZ = 18


@njit(**_JIT)
def _var_rhs(z, c, s, T, v, code, kp, out):
    """Right-hand side of the state and its sensitivities (kernel docstring).

    ``c``, ``s`` are cos and sin of z[2]. The Jacobian has only four nonzero entries
    besides row 2 (-sin, cos in column 2), so the products J W are written out: 5
    columns times 5 multiply-adds.
    """
    k, kr, kph, ir, cp, sp = _curv(code, kp, z[0], z[1], z[2], c, s)
    a, b = _jac_row(kr, kph, ir, cp, sp)
    out[0] = T * (c + v)
    out[1] = T * s
    out[2] = T * k
    # W rows: z[3:8] (x), z[8:13] (y), z[13:18] (theta)
    for j in range(5):
        w0 = z[3 + j]
        w1 = z[8 + j]
        w2 = z[13 + j]
        out[3 + j] = -T * s * w2
        out[8 + j] = T * c * w2
        out[13 + j] = T * (a * w0 + b * w1 + kph * w2)
    # d/dT of u_tau = T f: + f; d/dv of f: + e_x
    out[6] += c + v
    out[11] += s
    out[16] += k
    out[7] += T


@njit(**_JIT)
def _var_steps(z, T, v, dtau, i0, i1, code, kp, traj, work):
    """RK4 steps i0 .. i1-1 of the mesh dtau on the variational state z (in place).

    States are stored into traj[i + 1] when traj has dtau.size + 1 rows.
    """
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    w = work[4]
    store = traj.shape[0] == dtau.size + 1
    for step in range(i0, i1):
        h = dtau[step]
        th = z[2]
        c = math.cos(th)
        s = math.sin(th)
        _var_rhs(z, c, s, T, v, code, kp, k1)
        for i in range(NZ):
            w[i] = z[i] + 0.5 * h * k1[i]
        c2, s2 = _turn(c, s, th, 0.5 * h * k1[2])
        _var_rhs(w, c2, s2, T, v, code, kp, k2)
        for i in range(NZ):
            w[i] = z[i] + 0.5 * h * k2[i]
        c2, s2 = _turn(c, s, th, 0.5 * h * k2[2])
        _var_rhs(w, c2, s2, T, v, code, kp, k3)
        for i in range(NZ):
            w[i] = z[i] + h * k3[i]
        c2, s2 = _turn(c, s, th, h * k3[2])
        _var_rhs(w, c2, s2, T, v, code, kp, k4)
        for i in range(NZ):
            z[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if store:
            traj[step + 1, 0] = z[0]
            traj[step + 1, 1] = z[1]
            traj[step + 1, 2] = z[2]


@njit(**_JIT)
def _var_start(z, u0):
    """Start values: the state u0 and the sensitivities W = [I | 0 | 0]."""
    for i in range(NZ):
        z[i] = 0.0
    z[0] = u0[0]
    z[1] = u0[1]
    z[2] = u0[2]
    z[3] = 1.0
    z[9] = 1.0
    z[15] = 1.0


@njit(**_JIT)
def _var_out(z, out):
    """The public 18-vector (u, Y row-major, du/dT, du/dv) from the internal layout."""
    for i in range(3):
        out[i] = z[i]
        for j in range(3):
            out[3 + 3 * i + j] = z[3 + 5 * i + j]
        out[12 + i] = z[3 + 5 * i + 3]
        out[15 + i] = z[3 + 5 * i + 4]


@njit(**_JIT)
def flow_var_mesh(u0, T, v, dtau, code, kp, traj):
    """Integrate the state and its variational system over tau in [0, 1] with RK4 steps dtau.

    ``dtau`` (summing to 1) is a fixed mesh in the scaled time tau = s/T: uniform, or graded
    towards the passages near r = 0 (:func:`solver.gm.orbits.make_mesh`). A mesh fixed in
    tau keeps the discrete map smooth in T and v.

    Returns a vector z of 18 entries: u(1) (3), the monodromy Y = du(1)/du0 (9, row-major),
    du(1)/dT (3), du(1)/dv (3). If ``traj`` has len(dtau) + 1 rows the states are stored.
    """
    z = np.empty(NZ)
    work = np.empty((5, NZ))
    _var_start(z, u0)
    if traj.shape[0] == dtau.size + 1:
        traj[0, :] = u0
    _var_steps(z, T, v, dtau, 0, dtau.size, code, kp, traj, work)
    out = np.empty(NZ)
    _var_out(z, out)
    return out


@njit(**_JIT)
def flow_var(u0, T, v, N, code, kp, traj):
    """:func:`flow_var_mesh` on the uniform mesh of N steps."""
    return flow_var_mesh(u0, T, v, np.full(N, 1.0 / N), code, kp, traj)


@njit(**_JIT)
def flow_segments(X, T, v, dtau, bounds, code, kp, traj):
    """Multiple shooting: integrate segment j from X[j] over the steps bounds[j]..bounds[j+1].

    All segments in one compiled call (no Python between them). Row j of the result is
    the 18-vector of :func:`flow_var_mesh` for segment j: its end state, the segment's
    Jacobian du/dX[j], and du/dT, du/dv, each with zero sensitivities at the segment's start.
    With ``traj`` of dtau.size + 1 rows the states are stored (each segment from its own
    start; the nodes bounds[j] hold X[j]).
    """
    m = X.shape[0]
    out = np.empty((m, NZ))
    z = np.empty(NZ)
    work = np.empty((5, NZ))
    store = traj.shape[0] == dtau.size + 1
    for j in range(m):
        _var_start(z, X[j])
        if store:
            traj[bounds[j], :] = X[j]
        _var_steps(z, T, v, dtau, bounds[j], bounds[j + 1], code, kp, traj, work)
        _var_out(z, out[j])
    return out


@njit(**_JIT)
def _rk4_step(u, v, h, code, kp, k1, k2, k3, k4, w, out):
    th = u[2]
    c = math.cos(th)
    s = math.sin(th)
    _rhs_cs(u, c, s, v, code, kp, k1)
    for i in range(3):
        w[i] = u[i] + 0.5 * h * k1[i]
    c2, s2 = _turn(c, s, th, 0.5 * h * k1[2])
    _rhs_cs(w, c2, s2, v, code, kp, k2)
    for i in range(3):
        w[i] = u[i] + 0.5 * h * k2[i]
    c2, s2 = _turn(c, s, th, 0.5 * h * k2[2])
    _rhs_cs(w, c2, s2, v, code, kp, k3)
    for i in range(3):
        w[i] = u[i] + h * k3[i]
    c2, s2 = _turn(c, s, th, h * k3[2])
    _rhs_cs(w, c2, s2, v, code, kp, k4)
    for i in range(3):
        out[i] = u[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(**_JIT)
def _hermite(t):
    """The cubic Hermite basis (h00, h10, h01, h11) on [0, 1] at t."""
    t2 = t * t
    t3 = t2 * t
    return 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2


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
                # Newton on the Hermite interpolant of y; its derivative is the
                # derivative basis (6t^2 - 6t, 3t^2 - 4t + 1, -6t^2 + 6t, 3t^2 - 2t)
                h00, h10, h01, h11 = _hermite(t)
                g = h00 * u[1] + h10 * h * f0[1] + h01 * un[1] + h11 * h * f1[1] - ysec
                dg = ((6 * t * t - 6 * t) * (u[1] - un[1]) + (3 * t * t - 4 * t + 1) * h * f0[1]
                      + (3 * t * t - 2 * t) * h * f1[1])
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
            h00, h10, h01, h11 = _hermite(t)
            events[nev, 0] = (step + t) * h
            for i in range(3):
                events[nev, 1 + i] = h00 * u[i] + h10 * h * f0[i] + h01 * un[i] + h11 * h * f1[i]
            nev += 1
        u[:] = un
        if store:
            traj[step + 1, :] = u
    return u, nev, sy, syy


@njit(**_JIT)
def _solve_small(A, b):
    """Solve A x = b in place for a small dense system (Gaussian elimination, partial pivoting).

    Returns False if a pivot vanishes (singular to working precision).
    """
    n = b.size
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if A[p, c] == 0.0:
            return False
        if p != c:
            for j in range(n):
                A[c, j], A[p, j] = A[p, j], A[c, j]
            b[c], b[p] = b[p], b[c]
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            if f != 0.0:
                for j in range(c, n):
                    A[r, j] -= f * A[c, j]
                b[r] -= f * b[c]
    for c in range(n - 1, -1, -1):
        acc = b[c]
        for j in range(c + 1, n):
            acc -= A[c, j] * b[j]
        b[c] = acc / A[c, c]
    return True


@njit(**_JIT)
def ms_newton_step(X, Xp, w, Ts, k, sym, uref, fref, dtau, bounds, code, kp, out_d, out_t,
                   out_M, traj):
    """One Newton step of multiple shooting with pseudo-arclength, in one compiled call.

    Unknowns X = (X_0, ..., X_{m-1}, T/Ts, v); equations (see
    :mod:`solver.gm.continuation`): the matching and closing defects of the segments, the
    phase condition fref . (X_0 - uref) = 0 and the arclength condition w . (X - Xp) = 0.
    The bordered Jacobian is block bidiagonal; it is solved by condensation onto
    (dX_0, dT, dv): dX_j = A_j dX_0 + C_j dp + r_j with A_{j+1} = Y_j A_j,
    C_{j+1} = Y_j C_j + B_j, r_{j+1} = Y_j r_j + G_j, which leaves a 5x5 system whose first
    block is A_m - P (A_m the monodromy). The same elimination with the right-hand side
    (0, ..., 0, 1) gives the tangent (the null vector of the Jacobian, w . t = 1).

    Writes the Newton step into out_d, the tangent into out_t and the monodromy A_m into
    out_M, and with ``traj`` of dtau.size + 1 rows the states at the mesh nodes. Returns
    the norm of the residual at X (defects and phase condition), or -1 when the condensed
    system is singular.
    """
    m = bounds.size - 1
    n = 3 * m
    c = 0.5 if sym else 1.0
    S = X[:n].reshape(m, 3)
    T = X[n] * Ts
    v = X[n + 1]
    seg = flow_segments(S, c * T, v, dtau, bounds, code, kp, traj)
    # residual G (m, 3)
    G = np.empty((m, 3))
    res2 = 0.0
    for j in range(m):
        for i in range(3):
            if j < m - 1:
                G[j, i] = seg[j, i] - S[j + 1, i]
            else:
                Pi = S[0, i] if (not sym or i == 0) else -S[0, i]
                G[j, i] = seg[j, i] - Pi
        if j == m - 1:
            G[j, 2] -= 2.0 * math.pi * k
        for i in range(3):
            res2 += G[j, i] * G[j, i]
    ph = 0.0
    for i in range(3):
        ph += fref[i] * (S[0, i] - uref[i])
    res2 += ph * ph
    arc = 0.0
    for i in range(n + 2):
        arc += w[i] * (X[i] - Xp[i])
    # recursion for A_j (3x3), C_j (3x2), r_j (3), accumulating the arclength row
    A = np.zeros((m + 1, 3, 3))
    C = np.zeros((m + 1, 3, 2))
    r = np.zeros((m + 1, 3))
    for i in range(3):
        A[0, i, i] = 1.0
    wA = np.zeros(3)
    wC = np.zeros(2)
    wr = 0.0
    for j in range(m):
        # arclength contributions of segment j's start state
        for i in range(3):
            wi = w[3 * j + i]
            if wi != 0.0:
                for q in range(3):
                    wA[q] += wi * A[j, i, q]
                for q in range(2):
                    wC[q] += wi * C[j, i, q]
                wr += wi * r[j, i]
        for i in range(3):
            for q in range(3):
                acc = 0.0
                for l in range(3):
                    acc += seg[j, 3 + 3 * i + l] * A[j, l, q]
                A[j + 1, i, q] = acc
            for q in range(2):
                acc = 0.0
                for l in range(3):
                    acc += seg[j, 3 + 3 * i + l] * C[j, l, q]
                C[j + 1, i, q] = acc
            C[j + 1, i, 0] += c * seg[j, 12 + i] * Ts
            C[j + 1, i, 1] += seg[j, 15 + i]
            acc = 0.0
            for l in range(3):
                acc += seg[j, 3 + 3 * i + l] * r[j, l]
            r[j + 1, i] = acc + G[j, i]
    for i in range(3):
        for q in range(3):
            out_M[i, q] = A[m, i, q]
    # the condensed 5x5 system, twice: Newton step and tangent
    K = np.zeros((5, 5))
    for i in range(3):
        for q in range(3):
            K[i, q] = A[m, i, q]
        K[i, 3] = C[m, i, 0]
        K[i, 4] = C[m, i, 1]
    K[0, 0] -= 1.0
    K[1, 1] -= -1.0 if sym else 1.0
    K[2, 2] -= -1.0 if sym else 1.0
    for q in range(3):
        K[3, q] = fref[q]
        K[4, q] = wA[q]
    K[4, 3] = wC[0] + w[n]
    K[4, 4] = wC[1] + w[n + 1]
    K2 = K.copy()
    b = np.empty(5)
    for i in range(3):
        b[i] = -r[m, i]
    b[3] = -ph
    b[4] = -arc - wr
    bt = np.zeros(5)
    bt[4] = 1.0
    if not (_solve_small(K, b) and _solve_small(K2, bt)):
        return -1.0
    # back-substitution dX_j = A_j dX_0 + C_j dp (+ r_j for the Newton step)
    for j in range(m):
        for i in range(3):
            dd = r[j, i] + C[j, i, 0] * b[3] + C[j, i, 1] * b[4]
            tt = C[j, i, 0] * bt[3] + C[j, i, 1] * bt[4]
            for q in range(3):
                dd += A[j, i, q] * b[q]
                tt += A[j, i, q] * bt[q]
            out_d[3 * j + i] = dd
            out_t[3 * j + i] = tt
    out_d[n] = b[3]
    out_d[n + 1] = b[4]
    out_t[n] = bt[3]
    out_t[n + 1] = bt[4]
    return math.sqrt(res2)
