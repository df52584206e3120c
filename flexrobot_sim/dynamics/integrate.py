"""Stiff time integration of M(q) ddq = rhs(q, dq, tau) with PD control in the loop.

Fast path: the generalized-alpha method (Chung & Hulbert 1993) in the form of Arnold & Bruels
(Multibody Syst. Dyn. 18, 2007), with the dynamic equilibrium enforced at t_{n+1} on the true
accelerations:

    q+ = q + h v + h^2 (1/2 - beta) a + h^2 beta a+,     v+ = v + h (1 - gamma) a + h gamma a+,
    (1 - alpha_m) a+ + alpha_m a = (1 - alpha_f) ddq+ + alpha_f ddq,   M(q+) ddq+ = rhs(q+, v+),

second order, unconditionally stable, with numerical dissipation of the unresolved high modes set
by rho_inf.  Each step is solved by modified Newton on ddq+ with the iteration matrix
M + gamma' C + beta' K from the constant stiffness/damping (gears, PD gains, K_el, D_el), LU
factorised once per step.  The whole loop is numba-compiled.

Accurate path: `radau_reference` integrates the same first-order system with scipy's Radau
(used by the benchmark and tests as the reference).
"""

import math

import numpy as np
from numba import njit

from .control import pd_torque, pd_torque_into
from .jit import internal, kernel
from .model import mass_and_rhs
from .solver_interface import RunResult

OK, NEWTON_FAILED, NOT_FINITE = 0, 1, 2


class IntegrationError(RuntimeError):
    """The integrator failed; the message names the sim time and the diverging state."""


def genalpha_coefficients(rho_inf: float):
    am = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
    af = rho_inf / (rho_inf + 1.0)
    gamma = 0.5 - am + af
    beta = 0.25 * (gamma + 0.5) ** 2
    return am, af, beta, gamma


@internal
def _lu_factor(A, piv):
    """In-place LU with partial pivoting (Doolittle); returns False when singular."""
    n = A.shape[0]
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        piv[k] = p
        if big == 0.0:
            return False
        if p != k:
            for j in range(n):
                tmp = A[k, j]
                A[k, j] = A[p, j]
                A[p, j] = tmp
        inv = 1.0 / A[k, k]
        for i in range(k + 1, n):
            A[i, k] *= inv
            f = A[i, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    A[i, j] -= f * A[k, j]
    return True


@internal
def _lu_solve(LU, piv, b):
    n = LU.shape[0]
    x = b.copy()
    for k in range(n):
        p = piv[k]
        if p != k:
            tmp = x[k]
            x[k] = x[p]
            x[p] = tmp
    for i in range(n):
        for j in range(i):
            x[i] -= LU[i, j] * x[j]
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            x[i] -= LU[i, j] * x[j]
        x[i] /= LU[i, i]
    return x


@njit(cache=True, inline="always")
def _stage(qn, vn, an, accn, acc_new, h, am, af, beta, gamma, mask, anew, q, v):
    """The stage of the module doc from the acceleration iterate acc_new: the pseudo-acceleration
    anew (every entry) and q, v at t_{n+1} (entries where mask is True), in place."""
    for i in range(qn.size):
        anew[i] = (af * accn[i] - am * an[i] + (1.0 - af) * acc_new[i]) / (1.0 - am)
        if mask[i]:
            q[i] = qn[i] + h * vn[i] + h * h * (0.5 - beta) * an[i] + h * h * beta * anew[i]
            v[i] = vn[i] + h * (1.0 - gamma) * an[i] + h * gamma * anew[i]


@internal
def _worst(q):
    """Index of the largest |q| component (a non-finite one first)."""
    worst = 0
    for i in range(q.size):
        if not math.isfinite(q[i]) or abs(q[i]) > abs(q[worst]):
            worst = i
    return worst


@njit(cache=True, inline="always")
def genalpha_loop(newton, W, D, x0, ref, gains, settings):
    """The generalized-alpha stepper (module doc) of every forward-dynamics path: genalpha_run's
    named inputs and RunResult, the Newton correction done by `newton`, an @njit function

        big = newton(it, q, v, tau, acc, D, W)

    that, at Newton iteration `it` with the stage state q, v, tau, corrects the acceleration
    iterate `acc` in place (free coordinates only) and returns max |correction| * beta', inf when
    non-finite, or a negative value when the iteration matrix is singular; W: its workspace.
    """
    h, out_every = settings.h_s, settings.out_every
    am, af, beta, gamma = settings.alpha_m, settings.alpha_f, settings.beta, settings.gamma
    tol, maxit = settings.newton_tol, settings.max_newton
    QD, DQD, DDQD, FF, presc = ref.q_d, ref.dq_d, ref.ddq_d, ref.tau_ff, ref.prescribed
    kp, kd, tau_max = gains.kp, gains.kd, gains.tau_max
    nsteps = QD.shape[0]
    n = x0.q.size
    nj = kp.size
    nout = nsteps // out_every
    Q = np.zeros((nout, n))
    V = np.zeros((nout, n))
    ACC = np.zeros((nout, n))
    TAU = np.zeros((nout, nj))
    # the carried state (q, v, a, acc) and the step's buffers, all updated in place
    q = x0.q.copy()
    v = x0.v.copy()
    a = x0.a.copy()
    acc = x0.acc.copy()
    every = np.ones(n, np.bool_)
    free = np.ones(n, np.bool_)
    for j in range(nj):
        if presc[j]:
            free[j] = False
            free[nj + j] = False
    qn = q.copy()
    vn = v.copy()
    acc_new = np.empty(n)
    anew = np.empty(n)
    tau = np.zeros(nj)
    for k in range(nsteps):
        for i in range(n):          # element loops: numba compiles a slice assignment as a broadcast kernel
            qn[i] = q[i]
            vn[i] = v[i]
        # predictor from the carried state only (chunked runs stay identical): the pseudo-
        # acceleration lags, a_n = ddq(t_n + (alpha_m - alpha_f) h) + O(h^2), which gives the slope
        for i in range(n):
            acc_new[i] = acc[i] + (acc[i] - a[i]) / (af - am) if af > am else acc[i]
        converged = False
        for it in range(maxit):
            _stage(qn, vn, a, acc, acc_new, h, am, af, beta, gamma, every, anew, q, v)
            for j in range(nj):
                if presc[j]:
                    q[j] = QD[k, j]
                    q[nj + j] = QD[k, j]
                    v[j] = DQD[k, j]
                    v[nj + j] = DQD[k, j]
                    acc_new[j] = DDQD[k, j]
                    acc_new[nj + j] = DDQD[k, j]
            pd_torque_into(q, v, QD[k], DQD[k], FF[k], kp, kd, tau_max, tau)
            big = newton(it, q, v, tau, acc_new, D, W)
            if big < 0.0:                                    # singular iteration matrix
                return RunResult(Q, V, ACC, TAU, q, v, a, acc, NEWTON_FAILED, k, 0)
            if not (big < 1e30):
                return RunResult(Q, V, ACC, TAU, q, v, a, acc, NOT_FINITE, k, _worst(q))
            if big <= tol:
                converged = True
                break
        if not converged:
            return RunResult(Q, V, ACC, TAU, q, v, a, acc, NEWTON_FAILED, k, _worst(q))
        # accept: the stage of the converged acc_new (prescribed entries keep q_d, dq_d)
        _stage(qn, vn, a, acc, acc_new, h, am, af, beta, gamma, free, anew, q, v)
        for i in range(n):
            a[i] = anew[i]
            acc[i] = acc_new[i]
        if (k + 1) % out_every == 0:
            o = (k + 1) // out_every - 1
            for i in range(n):
                Q[o, i] = q[i]
                V[o, i] = v[i]
                ACC[o, i] = acc[i]
            for j in range(nj):
                TAU[o, j] = tau[j]
    return RunResult(Q, V, ACC, TAU, q, v, a, acc, OK, nsteps, 0)


@njit(cache=True, inline="always")     # into genalpha_run, its one caller: one LLVM module less (issue 17)
def _direct_newton(it, q, v, tau, acc, D, W):
    """genalpha_loop's Newton correction for the direct form: M(q) acc = rhs(q, v, tau) on the
    free coordinates idx, with the iteration matrix M + gamma' Ct + beta' Kt LU factorised at
    the first iteration of each step (modified Newton)."""
    idx, S, piv, r, Kt, Ct, gp, bp = W
    nf = idx.size
    M, rhs = mass_and_rhs(q, v, tau, D)
    res = M @ acc - rhs
    for i in range(nf):
        r[i] = -res[idx[i]]
    if it == 0:
        for i in range(nf):
            for j in range(nf):
                S[i, j] = M[idx[i], idx[j]] + gp * Ct[idx[i], idx[j]] + bp * Kt[idx[i], idx[j]]
        if not _lu_factor(S, piv):
            return -1.0
    dx = _lu_solve(S, piv, r)
    big = 0.0
    for i in range(nf):
        acc[idx[i]] += dx[i]
        if not math.isfinite(dx[i]):
            big = np.inf
        big = max(big, abs(dx[i]) * bp)
    return big


@kernel
def genalpha_run(D, x0, ref, gains, tangent, settings):
    """Integrate ref.q_d.shape[0] steps of size settings.h_s from the state x0 (a StepState: q, v,
    the pseudo-acceleration a, acc = ddq), direct form M(q) ddq = rhs (model.mass_and_rhs).

    Named inputs (solver_interface): ref a Reference (desired motion and feed-forward at
    t0 + (k+1) h, prescribed joints), gains ControllerGains, tangent the constant Tangent (K, C) of
    the iteration matrix, settings GenAlphaSettings.  Stores every settings.out_every-th step.
    Returns a RunResult with status OK, NEWTON_FAILED or NOT_FINITE at step k_fail, worst = index
    of the largest |state| component.
    """
    n = x0.q.size
    nj = gains.kp.size
    presc = ref.prescribed
    free = np.ones(n, np.bool_)
    for j in range(nj):
        if presc[j]:
            free[j] = False
            free[nj + j] = False
    idx = np.nonzero(free)[0]
    nf = idx.size
    h, am, af = settings.h_s, settings.alpha_m, settings.alpha_f
    bp = h * h * settings.beta * (1.0 - af) / (1.0 - am)
    gp = h * settings.gamma * (1.0 - af) / (1.0 - am)
    W = (idx, np.zeros((nf, nf)), np.zeros(nf, np.int64), np.zeros(nf), tangent.K, tangent.C, gp, bp)
    return genalpha_loop(_direct_newton, W, D, x0, ref, gains, settings)


@kernel
def first_order_rhs(y, qd, dqd, ddqd, ff, kp, kd, tau_max, presc, D):
    """dy/dt of y = (q, dq) with PD control; prescribed joints follow (q_d, dq_d, ddq_d)."""
    n = y.size // 2
    nj = kp.size
    q = y[:n].copy()
    v = y[n:].copy()
    for j in range(nj):
        if presc[j]:
            q[j] = qd[j]
            q[nj + j] = qd[j]
            v[j] = dqd[j]
            v[nj + j] = dqd[j]
    tau = pd_torque(q[:nj], v[:nj], qd, dqd, ff, kp, kd, tau_max)
    M, rhs = mass_and_rhs(q, v, tau, D)
    if presc.any():
        free = np.ones(n, np.bool_)
        acc_p = np.zeros(n)
        for j in range(nj):
            if presc[j]:
                free[j] = False
                free[nj + j] = False
                acc_p[j] = ddqd[j]
                acc_p[nj + j] = ddqd[j]
        idx = np.nonzero(free)[0]
        rr = rhs - M @ acc_p
        Mf = np.empty((idx.size, idx.size))
        bf = np.empty(idx.size)
        for i in range(idx.size):
            bf[i] = rr[idx[i]]
            for j in range(idx.size):
                Mf[i, j] = M[idx[i], idx[j]]
        acc = acc_p.copy()
        sol = np.linalg.solve(Mf, bf)
        for i in range(idx.size):
            acc[idx[i]] = sol[i]
    else:
        acc = np.linalg.solve(M, rhs)
    out = np.empty(2 * n)
    out[:n] = v
    out[n:] = acc
    return out


def radau_reference(sim, t_out, *, rtol: float = 1e-8, atol: float | None = None):
    """Reference solution with scipy's Radau on the same model and control (simulate.Simulator
    `sim`), from its initial state, sampled at t_out.  Returns (Q, V, nfev, njev)."""
    from scipy.integrate import solve_ivp

    from .control import feedforward

    D = sim.model.data
    n = D.n
    g = sim.gains
    q, v, _, _ = sim.initial_state()
    y0 = np.concatenate([q, v])

    def fun(t, y):
        qd, dqd, ddqd = (x[0] for x in sim.desired(np.array([t])))
        ff = feedforward(sim.model, g, qd[None, :])[0]
        return first_order_rhs(y, qd, dqd, ddqd, ff, g.kp, g.kd, g.tau_max, sim.presc, D)

    def jac(t, y):
        # structured Jacobian: d ddq / d(q, dq) ~ -M^-1 (K_t, C_t) from the constant stiffness and
        # damping (gears, PD, K_el, D_el); Radau's Newton converges with it, accuracy is unaffected
        M, _ = mass_and_rhs(y[:n].copy(), y[n:].copy(), np.zeros(D.nj), D)
        Minv = np.linalg.inv(M)
        J = np.zeros((2 * n, 2 * n))
        J[:n, n:] = np.eye(n)
        J[n:, :n] = -Minv @ sim.Kt
        J[n:, n:] = -Minv @ sim.Ct
        for j in np.flatnonzero(sim.presc):
            for c in (j, D.nj + j):
                J[:, c] = 0.0
                J[:, n + c] = 0.0
                J[c, :] = 0.0
                J[n + c, :] = 0.0
        return J

    if atol is None:
        atol = rtol * 1e-3    # Ritz coordinates are ~1e-3 m: keep their absolute error well below
    sol = solve_ivp(fun, (float(t_out[0]), float(t_out[-1])), y0, method="Radau", t_eval=t_out,
                    rtol=rtol, atol=atol, jac=jac)
    if not sol.success:
        raise IntegrationError(f"Radau failed: {sol.message}")
    Y = sol.y.T
    return Y[:, :n], Y[:, n:], sol.nfev, sol.njev
