"""O(n) forward dynamics of the elastic chain in subsystem representation (paper sec. 3.3, ref. [4]:
Bremer, "Elastic Multibody Dynamics: A Direct Ritz Approach", Springer 2008, the recursive solution
for chains of subsystems; for rigid bodies it reduces to the articulated-body algorithm,
Featherstone, "Rigid Body Dynamics Algorithms", Springer 2008).

Subsystem j = motor-gearbox unit j (q_M,j, q_A,j) + its housing + the elastic link it carries
(Ritz coordinates q_e,j), described in its own reference frame O_j (the joint frame, which turns by
q_A,j about the axis u_j); the next subsystem is attached at the deformed link tip.  The mass
elements and their kinematics are exactly those of kinematics.chain (housings, Gauss slices with
foreshortening and Cardan slice rotations, payload), so this solves the same equations as the direct
form model.mass_and_rhs, M(q) ddq = Q - h(q, dq), to round-off, with cost linear in the number of
subsystems instead of the direct form's O(n^2) Jacobians and O(n^3) factorisation.

Spatial vectors are world components: motions A = (a, alpha) of a reference point, forces
F = (f, n) about it; the shift to a point displaced by d is X(d) A = (a + alpha x d, alpha),
X(d)^T F = (f, n + d x f).  Per subsystem (frame O_j; A_O its acceleration, ddq_e its Ritz accelerations):

    slices, tip:  A_k = X(c_k) A_O + Psi_k ddq_e + zeta_k        (zeta_k: velocity and centripetal terms)
    F_O = M_rr A_O + M_re ddq_e + b_r,     M_re^T A_O + M_ee ddq_e + b_e = Q_e
    M_rr = sum_k X_k^T M_k X_k + X_t^T P_t X_t,  M_re = sum_k X_k^T M_k Psi_k + X_t^T P_t Psi_t,
    M_ee = sum_k Psi_k^T M_k Psi_k + Psi_t^T P_t Psi_t            (P_t, beta_t: articulated child at the tip)

1. forward kinematics pass: frame poses, angular velocities, the local blocks of every subsystem;
2. backward pass: the child's articulated inertia enters through the tip, the elastic coordinates are
   condensed locally, ddq_e = -M_ee^{-1} (M_re^T A_O + b_e - Q_e), giving
   P_O = M_rr - M_re M_ee^{-1} M_re^T, beta_O = b_r - M_re M_ee^{-1} (b_e - Q_e); the joint then
   projects out q_A (with the motor q_M, coupled through the gear, condensed onto it):
   P_parent += X^T (P_O - P_O s s^T P_O / (s^T P_O s + k_A)) X,   s = (0, u_j)
   (k_A: the motor's block condensed onto q_A, zero in plain forward dynamics);
3. forward pass: ddq_A, ddq_M, ddq_e and the tip acceleration, subsystem by subsystem.

The same recursion solves (M(q) + S) y = Q - h for any additional subsystem-local matrix S (gear
coupling of (q_M, q_A), the motor's PD gains, the link's K_el and D_el): that is the iteration matrix
of the implicit integrator, so `genalpha_run` below does each Newton iteration in O(n) without
forming or factorising M.  `select_forward_dynamics` picks between this and the direct form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from flexrobot_common.errors import UserError

from . import integrate
from . import model as direct_model
from .gearbox import gear_torque
from .jit import internal, kernel
from .kinematics import _copy_mat, _copy_vec, _link_jacobians, _link_point, _matmul3, _matvec, _rot_axis_into

CHOICES = ("auto", "direct", "recursive")
# Measured with benchmarks/dynamics_bench.py (2 cores, shapes (3, 3, 2) per link): at 1 link both
# paths are within +-10 %, from 2 links on the recursion is faster per forward-dynamics evaluation
# and per integrator step (1.1-1.3x at 2 links, ~2-3x at 5, 5-20x at 10, 14-100x at 20).
CROSSOVER_LINKS = 2


# ----------------------------------------------------------------------------- spatial algebra
@internal
def _centripetal(w, c, out):
    """out[:3] = w x (w x c): the acceleration of a point at offset c on a frame turning at w."""
    c0 = w[1] * c[2] - w[2] * c[1]
    c1 = w[2] * c[0] - w[0] * c[2]
    c2 = w[0] * c[1] - w[1] * c[0]
    out[0] = w[1] * c2 - w[2] * c1
    out[1] = w[2] * c0 - w[0] * c2
    out[2] = w[0] * c1 - w[1] * c0


@internal
def _shift_inertia_add(P, d, out, PX):
    """out += X(d)^T P X(d) (P: 6x6 articulated inertia at the displaced point, d: displacement;
    PX: 6x6 scratch)."""
    # row i of P X is X^T applied to row i of P: (p, p' + d x p)
    for i in range(6):
        a0, a1, a2 = P[i, 0], P[i, 1], P[i, 2]
        PX[i, 0] = a0
        PX[i, 1] = a1
        PX[i, 2] = a2
        PX[i, 3] = P[i, 3] + d[1] * a2 - d[2] * a1
        PX[i, 4] = P[i, 4] + d[2] * a0 - d[0] * a2
        PX[i, 5] = P[i, 5] + d[0] * a1 - d[1] * a0
    for j in range(6):
        f0, f1, f2 = PX[0, j], PX[1, j], PX[2, j]
        out[0, j] += f0
        out[1, j] += f1
        out[2, j] += f2
        out[3, j] += PX[3, j] + d[1] * f2 - d[2] * f1
        out[4, j] += PX[4, j] + d[2] * f0 - d[0] * f2
        out[5, j] += PX[5, j] + d[0] * f1 - d[1] * f0


@internal
def _shift_force_add(F, d, out):
    """out += X(d)^T F = (f, n + d x f)."""
    out[0] += F[0]
    out[1] += F[1]
    out[2] += F[2]
    out[3] += F[3] + d[1] * F[2] - d[2] * F[1]
    out[4] += F[4] + d[2] * F[0] - d[0] * F[2]
    out[5] += F[5] + d[0] * F[1] - d[1] * F[0]


@internal
def _shift_motion(A, d, out):
    """out = X(d) A = (a + alpha x d, alpha)."""
    out[0] = A[0] + A[4] * d[2] - A[5] * d[1]
    out[1] = A[1] + A[5] * d[0] - A[3] * d[2]
    out[2] = A[2] + A[3] * d[1] - A[4] * d[0]
    out[3] = A[3]
    out[4] = A[4]
    out[5] = A[5]


@internal
def _add_body(m, c, I, w, zT, zR, g, P, b):
    """A mass element (mass m, world inertia I about its COG at offset c from the reference point,
    angular velocity w, COG bias accelerations zT, zR at zero reference acceleration):
    P += X(c)^T diag(m, I) X(c),  b += X(c)^T F  with the COG force F = (m (zT - g), I zR + w x I w),
    which is returned (f0, f1, f2, n0, n1, n2)."""
    P[0, 0] += m
    P[1, 1] += m
    P[2, 2] += m
    mc0, mc1, mc2 = m * c[0], m * c[1], m * c[2]
    # off-diagonal blocks: P[0:3, 3:6] = -m [c]x, P[3:6, 0:3] = m [c]x
    P[0, 4] += mc2
    P[0, 5] -= mc1
    P[1, 3] -= mc2
    P[1, 5] += mc0
    P[2, 3] += mc1
    P[2, 4] -= mc0
    P[4, 0] += mc2
    P[5, 0] -= mc1
    P[3, 1] -= mc2
    P[5, 1] += mc0
    P[3, 2] += mc1
    P[4, 2] -= mc0
    # I - m [c]x [c]x = I + m (|c|^2 1 - c c^T)
    cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
    for i in range(3):
        for k in range(3):
            P[3 + i, 3 + k] += I[i, k] - m * c[i] * c[k]
        P[3 + i, 3 + i] += m * cc
    f0, f1, f2, n0, n1, n2 = direct_model._cog_force(m, I, w, zT, zR, g)
    b[0] += f0
    b[1] += f1
    b[2] += f2
    b[3] += n0 + c[1] * f2 - c[2] * f1
    b[4] += n1 + c[2] * f0 - c[0] * f2
    b[5] += n2 + c[0] * f1 - c[1] * f0
    return f0, f1, f2, n0, n1, n2


@internal
def _add_elastic_coupling(m, c, I, JT, JR, ne, f0, f1, f2, n0, n1, n2, Mre, Mee, be, MP):
    """Coupling of a slice with its link's Ritz coordinates (JT, JR: COG velocity and angular
    velocity per dq_e): M_re += X(c)^T diag(m, I) Psi, M_ee += Psi^T diag(m, I) Psi (its lower
    triangle, all that _cholesky reads), b_e += Psi^T F.  MP: scratch (6, >= ne)."""
    for i in range(ne):
        t0, t1, t2 = m * JT[0, i], m * JT[1, i], m * JT[2, i]
        r0 = I[0, 0] * JR[0, i] + I[0, 1] * JR[1, i] + I[0, 2] * JR[2, i]
        r1 = I[1, 0] * JR[0, i] + I[1, 1] * JR[1, i] + I[1, 2] * JR[2, i]
        r2 = I[2, 0] * JR[0, i] + I[2, 1] * JR[1, i] + I[2, 2] * JR[2, i]
        MP[0, i] = t0
        MP[1, i] = t1
        MP[2, i] = t2
        MP[3, i] = r0
        MP[4, i] = r1
        MP[5, i] = r2
        Mre[0, i] += t0
        Mre[1, i] += t1
        Mre[2, i] += t2
        Mre[3, i] += r0 + c[1] * t2 - c[2] * t1
        Mre[4, i] += r1 + c[2] * t0 - c[0] * t2
        Mre[5, i] += r2 + c[0] * t1 - c[1] * t0
        be[i] += JT[0, i] * f0 + JT[1, i] * f1 + JT[2, i] * f2 + JR[0, i] * n0 + JR[1, i] * n1 + JR[2, i] * n2
    for i in range(ne):
        for k in range(i + 1):
            Mee[i, k] += (JT[0, k] * MP[0, i] + JT[1, k] * MP[1, i] + JT[2, k] * MP[2, i]
                          + JR[0, k] * MP[3, i] + JR[1, k] * MP[4, i] + JR[2, k] * MP[5, i])


@internal
def _cholesky(A, n):
    """In-place lower Cholesky factor of the leading n x n block; False if not positive definite."""
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        if not s > 0.0:
            return False
        s = math.sqrt(s)
        A[j, j] = s
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= A[i, k] * A[j, k]
            A[i, j] = t / s
    return True


@internal
def _cholesky_solve(L, n, x):
    """x <- (L L^T)^{-1} x in place (leading n entries)."""
    for i in range(n):
        t = x[i]
        for k in range(i):
            t -= L[i, k] * x[k]
        x[i] = t / L[i, i]
    for i in range(n - 1, -1, -1):
        t = x[i]
        for k in range(i + 1, n):
            t -= L[k, i] * x[k]
        x[i] = t / L[i, i]


@internal
def _cholesky_solve_columns(L, n, X):
    """_cholesky_solve of every column of X (leading n rows), the same arithmetic per column; the
    columns are interleaved so that their independent divisions overlap instead of queueing."""
    m = X.shape[1]
    for i in range(n):
        for c in range(m):
            t = X[i, c]
            for k in range(i):
                t -= L[i, k] * X[k, c]
            X[i, c] = t / L[i, i]
    for i in range(n - 1, -1, -1):
        for c in range(m):
            t = X[i, c]
            for k in range(i + 1, n):
                t -= L[k, i] * X[k, c]
            X[i, c] = t / L[i, i]


# ----------------------------------------------------------------------------- the recursion
@kernel
def generalized_forces(q, dq, tau_motor, D):
    """Applied generalized forces Q (n,): Q_M = tau - tau_gear, Q_A = tau_gear, Q_e = -K_el q_e - D_el dq_e
    (model.py's rhs + h), with the block-diagonal K_el, D_el applied link by link (O(n))."""
    Q = np.zeros(D.n)
    _generalized_forces_into(q, dq, tau_motor, D, Q)
    return Q


@internal
def _generalized_forces_into(q, dq, tau_motor, D, Q):
    """generalized_forces written into Q (every entry)."""
    nj = D.nj
    for j in range(nj):
        tg = gear_torque(D.c[j], D.d[j], q[j], q[nj + j], dq[j], dq[nj + j])
        Q[j] = tau_motor[j] - tg
        Q[nj + j] = tg
    base = 2 * nj
    for lk in range(D.l_L.size):
        e0 = D.l_e0[lk]
        ne = D.l_ne[lk]
        for i in range(ne):
            acc = 0.0
            for k in range(ne):
                acc -= D.K_el[e0 + i, e0 + k] * q[base + e0 + k] + D.D_el[e0 + i, e0 + k] * dq[base + e0 + k]
            Q[base + e0 + i] = acc


class RecursionWork(NamedTuple):
    """subsystem_solve's arrays (module doc), allocated once by recursion_workspace(D) and reused by
    every solve of an integration run (nj subsystems, E: the largest number of Ritz coordinates)."""

    Mrr: np.ndarray           # (nj, 6, 6) rigid block at O_j
    Mre: np.ndarray           # (nj, 6, E)
    Mee: np.ndarray           # (nj, E, E) its lower triangle (all that _cholesky reads)
    br: np.ndarray            # (nj, 6)
    be: np.ndarray            # (nj, E)
    Pt: np.ndarray            # (nj, 6, E) tip point velocity and angular velocity per dq_e
    zt: np.ndarray            # (nj, 6) tip bias acceleration (zero frame acceleration)
    dtip: np.ndarray          # (nj, 3) tip point - O_j
    doff: np.ndarray          # (nj, 3) O_j - previous end point
    zj: np.ndarray            # (nj, 6) bias acceleration of O_j (zero parent acceleration, no ddq_A)
    ax: np.ndarray            # (nj, 3) joint axis u_j (world)
    Pend: np.ndarray          # (nj, 6, 6) articulated inertia of everything beyond subsystem j, at its end point
    bend: np.ndarray          # (nj, 6)
    Kc: np.ndarray            # (nj, E, 7) M_ee^{-1} (M_re^T, b_e - Q_e): kc is the last column
    Ph: np.ndarray            # (nj, 6, 6) condensed subsystem inertia at O_j
    bh: np.ndarray            # (nj, 6)
    Dj: np.ndarray            # (nj,) joint pivots
    Qt: np.ndarray            # (nj,)
    S: np.ndarray             # scratch of kinematics._link_point
    JT: np.ndarray            # (3, E) slice Jacobians per dq_e
    JR: np.ndarray
    dumJ: np.ndarray          # (3, 1) empty parent Jacobian
    zero3: np.ndarray         # (3,) zeros, never written
    qv: np.ndarray            # (E,) one link's q_e, dq_e
    dqv: np.ndarray
    m33: np.ndarray           # (5, 3, 3) tmp, Ib, Ab, Aj, Rq
    v3: np.ndarray            # (11, 3) ob_r, ob_w, ob_aT, ob_aR, u, c, zT, lv, root, aT0, w
    frame_r: np.ndarray       # (3,) position and orientation of the current end frame
    frame_A: np.ndarray       # (3, 3)
    MP: np.ndarray            # (6, E) scratch of _add_elastic_coupling
    PP: np.ndarray            # (6, E) P_end Psi_t
    v6: np.ndarray            # (6, 6) fb, ba, Ps, Pc, Ap, Ao
    Pa: np.ndarray            # (6, 6) articulated inertia handed to the parent
    PX: np.ndarray            # (6, 6) scratch of _shift_inertia_add


def recursion_workspace(D) -> RecursionWork:
    """A RecursionWork of zeros for the robot D (ModelData): numpy from Python, and compiled as
    _recursion_workspace for the kernels (one source for both)."""
    nj = D.nj
    E = D.l_G.shape[3]
    return RecursionWork(
        np.zeros((nj, 6, 6)), np.zeros((nj, 6, E)), np.zeros((nj, E, E)), np.zeros((nj, 6)), np.zeros((nj, E)),
        np.zeros((nj, 6, E)), np.zeros((nj, 6)), np.zeros((nj, 3)), np.zeros((nj, 3)), np.zeros((nj, 6)),
        np.zeros((nj, 3)), np.zeros((nj, 6, 6)), np.zeros((nj, 6)), np.zeros((nj, E, 7)),
        np.zeros((nj, 6, 6)), np.zeros((nj, 6)), np.zeros(nj), np.zeros(nj),
        np.zeros((8, max(E, 3))), np.zeros((3, E)), np.zeros((3, E)), np.zeros((3, 1)), np.zeros(3),
        np.zeros(E), np.zeros(E), np.zeros((5, 3, 3)), np.zeros((11, 3)), np.zeros(3), np.zeros((3, 3)),
        np.zeros((6, E)), np.zeros((6, E)), np.zeros((6, 6)), np.zeros((6, 6)), np.zeros((6, 6)))


_recursion_workspace = internal(recursion_workspace)


def subsystem_solve(q, dq, D, Q, m_M, s_MA, s_AA, ce, ke, presc, y_p):
    """y (n,) with (M(q) + S) y = Q - h(q, dq), in O(n) by the subsystem recursion (module doc).

    Q: generalized forces (n,).  S: subsystem-local additions, per joint the symmetric block
    [[m_M - J_M i_G^2, s_MA], [s_MA, s_AA]] on (q_M,j, q_A,j) (m_M: total q_M diagonal, rotor included),
    per link ce D_el + ke K_el on its Ritz coordinates.  presc[j]: joint j follows the given
    accelerations y_p (q_M,j and q_A,j entries), its two equations are dropped (integrate.py's free set).
    Raises no exception: a non-positive-definite pivot gives NaN entries.  Python over
    subsystem_solve_into, the kernel the recursive stepper calls (a kernel of its own re-optimised
    the whole recursion: 3.5 s of cold compile, issue 17).
    """
    y = np.zeros(D.n)
    subsystem_solve_into(q, dq, D, Q, m_M, s_MA, s_AA, ce * D.D_el + ke * D.K_el, presc, y_p,
                         recursion_workspace(D), y)
    return y


# The three steps of the recursion (module doc), each over the model data D and the workspace W,
# called once each by subsystem_solve_into. Step 1 is a call: numba-IR inlined with the other two
# the recursion took 13.9 s of cold compile, with step 1 a call 11.2 s (numba's compile events, one
# process, 2026-12-18) for ~1 % more CPU per recursive simulate (5 links: 82.6-84.0 -> 82.8-85.1 ms,
# trees in turn); steps 2 and 3 are inlined (both calls as well saved 0.5 s more at ~6 % of the stepper)
@internal
def _local_blocks(q, dq, D, Q, S_el, W):
    """Step 1: forward kinematics pass; frame offsets doff, joint axes ax, bias zj of every joint
    frame and the local blocks Mrr, Mre, Mee, br, be, the tip maps Pt, zt, dtip of every subsystem;
    the payload enters as the articulated inertia Pend, bend beyond the last subsystem."""
    nj = D.nj
    g = D.g
    Mrr, Mre, Mee, br, be, Pt, zt = W.Mrr, W.Mre, W.Mee, W.br, W.be, W.Pt, W.zt
    dtip, doff, zj, ax, Pend, bend = W.dtip, W.doff, W.zj, W.ax, W.Pend, W.bend
    # the accumulated blocks start from zero; every other array is written before it is read
    Mrr.fill(0.0)
    Mre.fill(0.0)
    Mee.fill(0.0)
    br.fill(0.0)
    be.fill(0.0)
    Pend.fill(0.0)
    bend.fill(0.0)

    S, JT, JR, dumJ, zero3, qv, dqv, MP = W.S, W.JT, W.JR, W.dumJ, W.zero3, W.qv, W.dqv, W.MP
    tmp, Ib, Ab, Aj, Rq = W.m33[0], W.m33[1], W.m33[2], W.m33[3], W.m33[4]
    ob_r, ob_w, ob_aT, ob_aR, u, c, zT, lv, root, aT0, w = (W.v3[0], W.v3[1], W.v3[2], W.v3[3], W.v3[4],
                                                           W.v3[5], W.v3[6], W.v3[7], W.v3[8], W.v3[9],
                                                           W.v3[10])
    r = W.frame_r
    A = W.frame_A
    r.fill(0.0)
    w.fill(0.0)
    A.fill(0.0)
    for k in range(3):
        A[k, k] = 1.0
    for j in range(nj):
        qa = q[nj + j]
        dqa = dq[nj + j]
        _matvec(A, D.j_off[j], c)
        for k in range(3):
            doff[j, k] = c[k]
        _centripetal(w, c, zj[j])
        rO0, rO1, rO2 = r[0] + c[0], r[1] + c[1], r[2] + c[2]
        _matmul3(A, D.j_R[j], tmp)
        _matvec(tmp, D.j_axis[j], u)
        for k in range(3):
            ax[j, k] = u[k]
        zj[j, 3] = (w[1] * u[2] - w[2] * u[1]) * dqa
        zj[j, 4] = (w[2] * u[0] - w[0] * u[2]) * dqa
        zj[j, 5] = (w[0] * u[1] - w[1] * u[0]) * dqa
        for k in range(3):
            w[k] += u[k] * dqa
        _rot_axis_into(D.j_axis[j], qa, Rq)
        _matmul3(tmp, Rq, Aj)
        # housing j, rigid in the joint frame
        _matvec(Aj, D.h_c[j], c)
        _matmul3(Aj, D.h_I[j], tmp)
        _matmul3(tmp, Aj.T, Ib)
        _centripetal(w, c, zT)
        _add_body(D.h_m[j], c, Ib, w, zT, zero3, g, Mrr[j], br[j])
        lk = D.j_link[j]
        if lk >= 0:
            # link root: rigid offset l in the joint frame; its bias at zero A_O is w x (w x l)
            _matvec(Aj, D.l_off[lk], lv)
            root[0], root[1], root[2] = rO0 + lv[0], rO1 + lv[1], rO2 + lv[2]
            _centripetal(w, lv, aT0)
            e0 = D.l_e0[lk]
            ne = D.l_ne[lk]
            qs = qv[:ne]
            dqs = dqv[:ne]
            for i in range(ne):
                qs[i] = q[2 * nj + e0 + i]
                dqs[i] = dq[2 * nj + e0 + i]
            JTs = JT[:, :ne]
            JRs = JR[:, :ne]
            for k in range(D.l_np[lk]):
                for a in range(3):
                    for i in range(ne):
                        JTs[a, i] = 0.0
                        JRs[a, i] = 0.0
                _link_point(root, Aj, w, aT0, zero3, qs, dqs, qs[:0], D.l_xi[lk, k], D.l_G[lk, k],
                            D.l_Phi[lk, k], D.l_H[lk, k], ob_r, Ab, ob_w, ob_aT, ob_aR, S)
                _link_jacobians(Aj, dumJ, dumJ, 0, 0, ne, D.l_G[lk, k], D.l_Phi[lk, k], S, JTs, JRs)
                Ik = D.l_I[lk, k]
                for a in range(3):
                    for b in range(3):
                        Ib[a, b] = Ab[a, 0] * Ik[0] * Ab[b, 0] + Ab[a, 1] * Ik[1] * Ab[b, 1] \
                            + Ab[a, 2] * Ik[2] * Ab[b, 2]
                c[0] = ob_r[0] - rO0
                c[1] = ob_r[1] - rO1
                c[2] = ob_r[2] - rO2
                mk = D.l_m[lk, k]
                f0, f1, f2, n0, n1, n2 = _add_body(mk, c, Ib, ob_w, ob_aT, ob_aR, g, Mrr[j], br[j])
                _add_elastic_coupling(mk, c, Ib, JTs, JRs, ne, f0, f1, f2, n0, n1, n2, Mre[j], Mee[j], be[j], MP)
            for a in range(3):
                for i in range(ne):
                    JTs[a, i] = 0.0
                    JRs[a, i] = 0.0
            _link_point(root, Aj, w, aT0, zero3, qs, dqs, qs[:0], D.l_L[lk], D.t_G[lk], D.t_Phi[lk], D.t_H[lk],
                        ob_r, Ab, ob_w, ob_aT, ob_aR, S)
            _link_jacobians(Aj, dumJ, dumJ, 0, 0, ne, D.t_G[lk], D.t_Phi[lk], S, JTs, JRs)
            for i in range(ne):
                for k in range(3):
                    Pt[j, k, i] = JTs[k, i]
                    Pt[j, 3 + k, i] = JRs[k, i]
            for k in range(3):
                zt[j, k] = ob_aT[k]
                zt[j, 3 + k] = ob_aR[k]
            dtip[j, 0] = ob_r[0] - rO0
            dtip[j, 1] = ob_r[1] - rO1
            dtip[j, 2] = ob_r[2] - rO2
            # elastic forces and the local shift of the Ritz block
            for i in range(ne):
                be[j, i] -= Q[2 * nj + e0 + i]
                for k in range(i + 1):
                    Mee[j, i, k] += S_el[e0 + i, e0 + k]
            _copy_vec(ob_r, r)
            _copy_mat(Ab, A)
            _copy_vec(ob_w, w)
        else:
            r[0], r[1], r[2] = rO0, rO1, rO2
            _copy_mat(Aj, A)
    # payload, rigid in the last end frame
    _matvec(A, D.p_c, c)
    _matmul3(A, D.p_I, tmp)
    _matmul3(tmp, A.T, Ib)
    _centripetal(w, c, zT)
    _add_body(D.p_m, c, Ib, w, zT, zero3, g, Pend[nj - 1], bend[nj - 1])



@njit(cache=True, inline="always")
def _backward_condense(D, Q, m_M, s_MA, s_AA, presc, y_p, W):
    """Step 2: backward pass, condensing each subsystem onto its parent (Ph, bh at O_j, Kc, the
    joint pivots Dj and forces Qt); returns True when a pivot is not positive (no solution)."""
    nj = D.nj
    Mrr, Mre, Mee, br, be, Pt, zt = W.Mrr, W.Mre, W.Mee, W.br, W.be, W.Pt, W.zt
    dtip, doff, zj, ax, Pend, bend = W.dtip, W.doff, W.zj, W.ax, W.Pend, W.bend
    Kc, Ph, bh, Dj, Qt = W.Kc, W.Ph, W.bh, W.Dj, W.Qt
    fail = False
    PP, Pa, PX = W.PP, W.Pa, W.PX
    fb, ba, Ps, Pc = W.v6[0], W.v6[1], W.v6[2], W.v6[3]
    for j in range(nj - 1, -1, -1):
        lk = D.j_link[j]
        Mj = Mrr[j]
        bj = br[j]
        if lk >= 0:
            ne = D.l_ne[lk]
            d = dtip[j]
            P = Pend[j]
            _shift_inertia_add(P, d, Mj, PX)
            for a in range(6):
                acc = bend[j, a]
                for b in range(6):
                    acc += P[a, b] * zt[j, b]
                fb[a] = acc
            _shift_force_add(fb, d, bj)
            for a in range(6):
                for i in range(ne):
                    acc = 0.0
                    for b in range(6):
                        acc += P[a, b] * Pt[j, b, i]
                    PP[a, i] = acc
            Me = Mee[j]
            for i in range(ne):
                # X(d)^T (P Psi_t) column i
                Mre[j, 0, i] += PP[0, i]
                Mre[j, 1, i] += PP[1, i]
                Mre[j, 2, i] += PP[2, i]
                Mre[j, 3, i] += PP[3, i] + d[1] * PP[2, i] - d[2] * PP[1, i]
                Mre[j, 4, i] += PP[4, i] + d[2] * PP[0, i] - d[0] * PP[2, i]
                Mre[j, 5, i] += PP[5, i] + d[0] * PP[1, i] - d[1] * PP[0, i]
                acc = 0.0
                for a in range(6):
                    acc += Pt[j, a, i] * fb[a]
                be[j, i] += acc
                for k in range(i + 1):          # the lower triangle (all that _cholesky reads)
                    acc = 0.0
                    for a in range(6):
                        acc += Pt[j, a, i] * PP[a, k]
                    Me[i, k] += acc
            # condense the Ritz coordinates: Kc = M_ee^{-1} (M_re^T, b_e - Q_e), one solve of 7 columns
            if not _cholesky(Me, ne):
                fail = True
            Kj = Kc[j]
            for i in range(ne):
                for a in range(6):
                    Kj[i, a] = Mre[j, a, i]
                Kj[i, 6] = be[j, i]
            _cholesky_solve_columns(Me, ne, Kj)
            for a in range(6):
                acc = bj[a]
                for i in range(ne):
                    acc -= Mre[j, a, i] * Kj[i, 6]
                bh[j, a] = acc
                for b in range(6):
                    acc = Mj[a, b]
                    for i in range(ne):
                        acc -= Mre[j, a, i] * Kc[j, i, b]
                    Ph[j, a, b] = acc
        else:
            for a in range(6):
                bh[j, a] = bj[a] + bend[j, a]
                for b in range(6):
                    Ph[j, a, b] = Mj[a, b] + Pend[j, a, b]
        # the joint: s = (0, u); the motor is condensed onto q_A through the gear block
        Phj = Ph[j]
        for a in range(6):
            Ps[a] = Phj[a, 3] * ax[j, 0] + Phj[a, 4] * ax[j, 1] + Phj[a, 5] * ax[j, 2]
            acc = bh[j, a]
            for b in range(6):
                acc += Phj[a, b] * zj[j, b]
            Pc[a] = acc
        if presc[j]:
            yA = y_p[nj + j]
            for a in range(6):
                ba[a] = Pc[a] + Ps[a] * yA
                for b in range(6):
                    Pa[a, b] = Phj[a, b]
        else:
            sPs = ax[j, 0] * Ps[3] + ax[j, 1] * Ps[4] + ax[j, 2] * Ps[5]
            Dj[j] = sPs + s_AA[j] - s_MA[j] * s_MA[j] / m_M[j]
            Qt[j] = Q[nj + j] - s_MA[j] * Q[j] / m_M[j]
            if not Dj[j] > 0.0:
                fail = True
            nu = (Qt[j] - (ax[j, 0] * Pc[3] + ax[j, 1] * Pc[4] + ax[j, 2] * Pc[5])) / Dj[j]
            for a in range(6):
                ba[a] = Pc[a] + Ps[a] * nu
                for b in range(6):
                    Pa[a, b] = Phj[a, b] - Ps[a] * Ps[b] / Dj[j]
        if j > 0:
            _shift_inertia_add(Pa, doff[j], Pend[j - 1], PX)
            _shift_force_add(ba, doff[j], bend[j - 1])

    return fail


@njit(cache=True, inline="always")
def _forward_accelerations(D, Q, m_M, s_MA, presc, y_p, W, y):
    """Step 3: forward pass, the accelerations ddq_A, ddq_M, ddq_e subsystem by subsystem into y."""
    nj = D.nj
    Pt, zt, dtip, doff, zj, ax = W.Pt, W.zt, W.dtip, W.doff, W.zj, W.ax
    Kc, Ph, bh, Dj, Qt = W.Kc, W.Ph, W.bh, W.Dj, W.Qt
    Ap, Ao = W.v6[4], W.v6[5]
    Ap.fill(0.0)
    for j in range(nj):
        _shift_motion(Ap, doff[j], Ao)
        for a in range(6):
            Ao[a] += zj[j, a]
        if presc[j]:
            yA = y_p[nj + j]
            y[j] = y_p[j]
        else:
            Phj = Ph[j]
            acc = 0.0
            for k in range(3):
                row = bh[j, 3 + k]
                for b in range(6):
                    row += Phj[3 + k, b] * Ao[b]
                acc += ax[j, k] * row
            yA = (Qt[j] - acc) / Dj[j]
            y[j] = (Q[j] - s_MA[j] * yA) / m_M[j]
        y[nj + j] = yA
        for k in range(3):
            Ao[3 + k] += ax[j, k] * yA
        lk = D.j_link[j]
        if lk >= 0:
            e0 = D.l_e0[lk]
            ne = D.l_ne[lk]
            _shift_motion(Ao, dtip[j], Ap)
            for a in range(6):
                Ap[a] += zt[j, a]
            for i in range(ne):
                acc = Kc[j, i, 6]
                for b in range(6):
                    acc += Kc[j, i, b] * Ao[b]
                ye = -acc
                y[2 * nj + e0 + i] = ye
                for a in range(6):
                    Ap[a] += Pt[j, a, i] * ye
        else:
            _copy_vec(Ao, Ap)


@kernel
def subsystem_solve_into(q, dq, D, Q, m_M, s_MA, s_AA, S_el, presc, y_p, W, y):
    """subsystem_solve with the Ritz block S_el = ce D_el + ke K_el given (constant over a run), the
    workspace W (a RecursionWork, recursion_workspace) and the result written into y (n,)."""
    _local_blocks(q, dq, D, Q, S_el, W)
    fail = _backward_condense(D, Q, m_M, s_MA, s_AA, presc, y_p, W)
    _forward_accelerations(D, Q, m_M, s_MA, presc, y_p, W, y)
    if fail:
        y.fill(np.nan)


def accelerations(q, dq, tau_motor, D):
    """Forward dynamics ddq (n,) of M(q) ddq = rhs(q, dq, tau) (model.py), by the O(n) recursion:
    subsystem_solve with no subsystem-local additions (Python over the two kernels: a kernel of its
    own would re-optimise the whole recursion, ~4 s of cold compile, issue 17)."""
    nj = D.nj
    Q = generalized_forces(q, dq, tau_motor, D)
    zeros = np.zeros(nj)
    return subsystem_solve(q, dq, D, Q, D.rotor.copy(), zeros, zeros, 0.0, 0.0,
                           np.zeros(nj, np.bool_), np.zeros(D.n))


# ----------------------------------------------------------------------------- implicit integration
@njit(cache=True, inline="always")     # into genalpha_run, its one caller: one LLVM module less (issue 17)
def _recursive_newton(it, q, v, tau, acc_new, D, W):
    """integrate.genalpha_loop's Newton correction by one `subsystem_solve` (genalpha_run doc)."""
    sMMx, sMA, sAA, mM, S_el, presc, bp, R, G, y = W
    n = q.size
    nj = D.nj
    nl = D.l_L.size
    base = 2 * nj
    _generalized_forces_into(q, v, tau, D, G)
    for j in range(nj):
        G[j] += sMMx[j] * acc_new[j] + sMA[j] * acc_new[nj + j]
        G[nj + j] += sMA[j] * acc_new[j] + sAA[j] * acc_new[nj + j]
    for lk in range(nl):
        e0 = D.l_e0[lk]
        ne = D.l_ne[lk]
        for i in range(ne):
            s = 0.0
            for kk in range(ne):
                s += S_el[e0 + i, e0 + kk] * acc_new[base + e0 + kk]
            G[base + e0 + i] += s
    subsystem_solve_into(q, v, D, G, mM, sMA, sAA, S_el, presc, acc_new, R, y)
    big = 0.0
    for i in range(n):
        dx = y[i] - acc_new[i]
        acc_new[i] = y[i]
        if not math.isfinite(dx):
            big = np.inf
        big = max(big, abs(dx) * bp)
    return big


@kernel
def genalpha_run(D, x0, ref, gains, tangent, settings):
    """integrate.genalpha_run with each Newton iteration done by the O(n) recursion.

    Same named inputs, RunResult and status codes (the same stepper, integrate.genalpha_loop).  The
    Newton correction dx of the acceleration solves (M + gamma' C + beta' K) dx = rhs - M a with
    C, K the constant gear/PD/K_el/D_el tangent (built here from D and the gains: the same matrices
    as the simulator's Tangent, which is therefore unused); since that matrix is M plus
    subsystem-local blocks, y = a + dx solves (M + gamma' C + beta' K) y = Q - h + (gamma' C +
    beta' K) a, one `subsystem_solve` (M at the current iterate, so no factorisation is kept
    between iterations).
    """
    kp, kd = gains.kp, gains.kd
    nj = kp.size
    h, am, af = settings.h_s, settings.alpha_m, settings.alpha_f
    bp = h * h * settings.beta * (1.0 - af) / (1.0 - am)
    gp = h * settings.gamma * (1.0 - af) / (1.0 - am)
    sMMx = np.zeros(nj)         # shift on q_M (rotor excluded)
    sMA = np.zeros(nj)
    sAA = np.zeros(nj)
    mM = np.zeros(nj)
    for j in range(nj):
        sMMx[j] = gp * (D.d[j] + kd[j]) + bp * (D.c[j] + kp[j])
        sMA[j] = -(gp * D.d[j] + bp * D.c[j])
        sAA[j] = gp * D.d[j] + bp * D.c[j]
        mM[j] = D.rotor[j] + sMMx[j]
    n = D.n
    S_el = gp * D.D_el + bp * D.K_el         # the Ritz part of gamma' C + beta' K, constant
    W = (sMMx, sMA, sAA, mM, S_el, ref.prescribed, bp, _recursion_workspace(D), np.zeros(n), np.zeros(n))
    return integrate.genalpha_loop(_recursive_newton, W, D, x0, ref, gains, settings)


# ----------------------------------------------------------------------------- selection
@dataclass(frozen=True)
class ForwardDynamics:
    """One forward-dynamics path behind the model interface.

    accelerations(q, dq, tau, D) -> ddq (Python over the path's kernels) and genalpha_run(...)
    (integrate.genalpha_run's signature, a numba kernel), both on the ModelData `model.data`.
    """

    name: str               # "direct" or "recursive"
    accelerations: object
    genalpha_run: object


def resolved_dynamics(choice: str, n_links: int) -> str:
    """"direct" or "recursive" for simulation.dynamics = choice ("auto": the recursion from
    CROSSOVER_LINKS elastic links on)."""
    if choice not in CHOICES:
        raise UserError(f"simulation.dynamics = {choice!r} is not one of {', '.join(CHOICES)}")
    if choice == "auto":
        return "recursive" if n_links >= CROSSOVER_LINKS else "direct"
    return choice


def select_forward_dynamics(model, choice: str = "auto") -> ForwardDynamics:
    """The forward dynamics for `model` (model.Model): "direct" (M(q) ddq = rhs, model.py),
    "recursive" (this module) or "auto": the recursion from CROSSOVER_LINKS elastic links on
    (the measured crossover, deterministic, so a robot always runs the same arithmetic)."""
    choice = resolved_dynamics(choice, len(model.links))
    if choice == "direct":
        return ForwardDynamics("direct", direct_model.accelerations, integrate.genalpha_run)
    return ForwardDynamics("recursive", accelerations, genalpha_run)
