"""Named inputs and result of the generalized-alpha steppers (integrate.genalpha_run and
subsystem_dynamics.genalpha_run), issue 15: "a swapped kp/kd or alpha_m/alpha_f cannot pass silently".

Each input is a numba-compatible named tuple that can only be built by keyword (a positional call
raises TypeError), with its arrays made contiguous float64 (bool for `prescribed`) and its scalars cast
to float or int once, so every robot passes the same numba types (no recompilation per layout).  The
kernels read the fields by name; the result is a plain named tuple (numba builds it) whose fields
simulate.Simulator reads by name.
"""

from __future__ import annotations

from collections import namedtuple
from typing import NamedTuple

import numpy as np


def _f(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64)


class ControllerGains(namedtuple("ControllerGains", ["kp", "kd", "tau_max"])):
    """PD gains of the motor-side law (control.pd_torque): kp [N m/rad], kd [N m s/rad], the
    torque limit tau_max [N m], each (nj,)."""

    __slots__ = ()

    def __new__(cls, *, kp, kd, tau_max):
        kp, kd, tau_max = _f(kp), _f(kd), _f(tau_max)
        if not kp.ndim == kd.ndim == tau_max.ndim == 1 or not kp.size == kd.size == tau_max.size:
            raise ValueError("kp, kd and tau_max must be (nj,) arrays of one length")
        return super().__new__(cls, kp, kd, tau_max)


class Reference(namedtuple("Reference", ["q_d", "dq_d", "ddq_d", "tau_ff", "prescribed"])):
    """Desired joint motion at the step ends t0 + (k+1) h, k = 0 .. n_steps-1: q_d [rad], dq_d
    [rad/s], ddq_d [rad/s^2], feed-forward torque tau_ff [N m], each (n_steps, nj); prescribed (nj,)
    bool: joints driven kinematically (q_M = q_A = q_d).  n_steps = q_d.shape[0]."""

    __slots__ = ()

    def __new__(cls, *, q_d, dq_d, ddq_d, tau_ff, prescribed):
        q_d, dq_d, ddq_d, tau_ff = _f(q_d), _f(dq_d), _f(ddq_d), _f(tau_ff)
        if not q_d.ndim == 2 or not q_d.shape == dq_d.shape == ddq_d.shape == tau_ff.shape:
            raise ValueError("q_d, dq_d, ddq_d and tau_ff must be (n_steps, nj) arrays of one shape")
        prescribed = np.ascontiguousarray(prescribed, dtype=np.bool_)
        if prescribed.shape != (q_d.shape[1],):
            raise ValueError("prescribed must be a (nj,) bool array")
        return super().__new__(cls, q_d, dq_d, ddq_d, tau_ff, prescribed)


class Tangent(namedtuple("Tangent", ["K", "C"])):
    """Constant stiffness K [N/m, N m/rad] and damping C of the Newton iteration matrix
    M + gamma' C + beta' K, each (n, n) (gears, PD gains, K_el, D_el); the recursion builds its own."""

    __slots__ = ()

    def __new__(cls, *, K, C):
        K, C = _f(K), _f(C)
        if K.ndim != 2 or K.shape != C.shape or K.shape[0] != K.shape[1]:
            raise ValueError("K and C must be square arrays of one shape")
        return super().__new__(cls, K, C)


class GenAlphaSettings(namedtuple("GenAlphaSettings", ["h_s", "out_every", "alpha_m", "alpha_f", "beta",
                                                       "gamma", "newton_tol", "max_newton"])):
    """Step size h_s [s], store every out_every-th step, the generalized-alpha coefficients
    (integrate.genalpha_coefficients: Chung & Hulbert 1993, eq. (25)), the Newton tolerance on
    max |d ddq| beta' [same unit as q] and the Newton iteration limit."""

    __slots__ = ()

    def __new__(cls, *, h_s, out_every, alpha_m, alpha_f, beta, gamma, newton_tol, max_newton):
        return super().__new__(cls, float(h_s), int(out_every), float(alpha_m), float(alpha_f), float(beta),
                               float(gamma), float(newton_tol), int(max_newton))


class StepState(namedtuple("StepState", ["q", "v", "a", "acc"])):
    """The carried integrator state: q, v = dq, the pseudo-acceleration a and acc = ddq, each (n,)."""

    __slots__ = ()

    def __new__(cls, *, q, v, a, acc):
        q, v, a, acc = _f(q), _f(v), _f(a), _f(acc)
        if not q.ndim == 1 or not q.shape == v.shape == a.shape == acc.shape:
            raise ValueError("q, v, a and acc must be (n,) arrays of one length")
        return super().__new__(cls, q, v, a, acc)


class RunResult(NamedTuple):
    """A stepper run: the stored samples Q, V, ACC (n_out, n), TAU (n_out, nj) motor torques; the
    final state q, v, a, acc; status (integrate.OK, NEWTON_FAILED, NOT_FINITE) at step k_fail;
    worst: index of the largest |state| component when it failed."""

    Q: np.ndarray
    V: np.ndarray
    ACC: np.ndarray
    TAU: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    acc: np.ndarray
    status: int
    k_fail: int
    worst: int

    def final_state(self) -> StepState:
        return StepState(q=self.q, v=self.v, a=self.a, acc=self.acc)
