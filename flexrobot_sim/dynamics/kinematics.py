"""Chain kinematics of the elastic robot: every mass element's pose, Jacobians and bias accelerations.

The serial chain (paper section 2, Fig. 3): joint j sits at a fixed offset in the tip frame of the
body before it (the world frame for j = 0), turned by a fixed rotation, and rotates by q_A[j] about
its axis; the joint frame carries the rigid housing j (mass, COG, inertia) and, optionally, an
elastic link clamped at a fixed offset in the joint frame and running along its x axis.  The next
joint sits at the *deformed* link tip, turned by the tip slice rotation, so the elastic
displacements enter the kinematics of all following bodies.  The payload is a rigid body in the
last tip frame.

Mass elements ("bodies"): the housings, the Gauss slices of every link (slice position
r = (xi - 1/2 q^T H q, v, w) and rotation (theta, -w', v') as Cardan x-y-z angles, eq. (1)), and the
payload.  For each body the forward pass returns its mass m, world inertia I, position r,
angular velocity omega, the world Jacobians J_T = dr/dz, J_R = d omega / d dz and the bias
accelerations a_T = dJ_T/dt dz, a_R = dJ_R/dt dz, all exact for the model's kinematics, so that the
projection equation  sum J_T^T m (J_T ddz + a_T - g) + J_R^T (I (J_R ddz + a_R) + omega x I omega)
is the exact Lagrange equation of the kinetic energy 1/2 sum (m v.v + omega.I omega).

z = (q_A, q_e) are the mechanical coordinates (the motor coordinates q_M only couple through the
gear spring).  The arrays come from model.build_model (a ModelData named tuple).  The hot loops
write into preallocated arrays (no temporaries; the series functions allocate their workspace once),
and the small helpers are inlined into their callers (inline="always"): numba then prunes most of
the reference counting of their array arguments, which otherwise costs an atomic operation per
array per call and dominated these kernels.  The once-per-sample walk (_chain_walk, shared by
chain() with Jacobians and by the root loads and end-effector pose with known accelerations) and
the link point of a slice (_link_point, shared with the recursion's step 1) are plain calls
instead: numba-IR inlining multiplies the cold compile time of every caller, and the call costs a
few per cent of those kernels at most (issue 17).  The undeformed robot (q_e = 0) has its own walk
(rigid_robot.py).
Kernels that only other kernels call are `jit.internal` (no Python entry wrapper, which unboxes
ModelData's 36 arrays, to compile), and copies are element loops (_copy_vec, _copy_mat): numba
lowers every slice assignment as a broadcasting loop nest of its own.
"""

from typing import NamedTuple

import numpy as np
from numba import njit

from .jit import internal, kernel


@njit(cache=True, inline="always")
def _rot_axis_into(axis, angle, R):
    """Rodrigues rotation matrix about the unit vector axis, written into R (no allocation)."""
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = axis[0], axis[1], axis[2]
    C = 1.0 - c
    R[0, 0] = c + x * x * C
    R[0, 1] = x * y * C - z * s
    R[0, 2] = x * z * C + y * s
    R[1, 0] = y * x * C + z * s
    R[1, 1] = c + y * y * C
    R[1, 2] = y * z * C - x * s
    R[2, 0] = z * x * C - y * s
    R[2, 1] = z * y * C + x * s
    R[2, 2] = c + z * z * C


@njit(cache=True, inline="always")
def _cardan_xyz(phi0, phi1, phi2, R, T):
    """R = Rx(phi0) Ry(phi1) Rz(phi2); T = [u1 u2 u3] with omega_rel = T dphi (root-frame components)."""
    ca, sa = np.cos(phi0), np.sin(phi0)
    cb, sb = np.cos(phi1), np.sin(phi1)
    cc, sc = np.cos(phi2), np.sin(phi2)
    R[0, 0] = cb * cc
    R[0, 1] = -cb * sc
    R[0, 2] = sb
    R[1, 0] = ca * sc + sa * sb * cc
    R[1, 1] = ca * cc - sa * sb * sc
    R[1, 2] = -sa * cb
    R[2, 0] = sa * sc - ca * sb * cc
    R[2, 1] = sa * cc + ca * sb * sc
    R[2, 2] = ca * cb
    T[0, 0] = 1.0
    T[1, 0] = 0.0
    T[2, 0] = 0.0
    T[0, 1] = 0.0
    T[1, 1] = ca
    T[2, 1] = sa
    T[0, 2] = sb
    T[1, 2] = -sa * cb
    T[2, 2] = ca * cb


@njit(cache=True, inline="always")
def _matvec(A, x, out):
    for i in range(3):
        out[i] = A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2]


@njit(cache=True, inline="always")
def _matmul3(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


# Element loops instead of numba's slice assignment (x[:] = y, x[i] = row): that one keeps reference-
# count operations the compiler cannot prune, and they then block the pruning of the function's
# other ones (an atomic operation each, the dominant cost of these small kernels).
@njit(cache=True, inline="always")
def _copy_vec(src, dst):
    for i in range(src.shape[0]):
        dst[i] = src[i]


@njit(cache=True, inline="always")
def _copy_mat(src, dst):
    for i in range(src.shape[0]):
        for k in range(src.shape[1]):
            dst[i, k] = src[i, k]


@njit(cache=True, inline="always")
def _set_identity3(A):
    for i in range(3):
        for k in range(3):
            A[i, k] = 1.0 if i == k else 0.0


@njit(cache=True, inline="always")
def _offset(r, A, w, JT, JR, aT, aR, p, ncol, o_r, o_JT, o_aT):
    """Point at offset p (frame coordinates) of a rigid frame: position, J_T and bias a_T (may alias)."""
    d0 = A[0, 0] * p[0] + A[0, 1] * p[1] + A[0, 2] * p[2]
    d1 = A[1, 0] * p[0] + A[1, 1] * p[1] + A[1, 2] * p[2]
    d2 = A[2, 0] * p[0] + A[2, 1] * p[1] + A[2, 2] * p[2]
    for c in range(ncol):
        j0, j1, j2 = JR[0, c], JR[1, c], JR[2, c]
        o_JT[0, c] = JT[0, c] + j1 * d2 - j2 * d1
        o_JT[1, c] = JT[1, c] + j2 * d0 - j0 * d2
        o_JT[2, c] = JT[2, c] + j0 * d1 - j1 * d0
    # w x (w x d) and aR x d
    c0 = w[1] * d2 - w[2] * d1
    c1 = w[2] * d0 - w[0] * d2
    c2 = w[0] * d1 - w[1] * d0
    o_aT[0] = aT[0] + aR[1] * d2 - aR[2] * d1 + w[1] * c2 - w[2] * c1
    o_aT[1] = aT[1] + aR[2] * d0 - aR[0] * d2 + w[2] * c0 - w[0] * c2
    o_aT[2] = aT[2] + aR[0] * d1 - aR[1] * d0 + w[0] * c1 - w[1] * c0
    o_r[0] = r[0] + d0
    o_r[1] = r[1] + d1
    o_r[2] = r[2] + d2


@njit(cache=True, inline="always")
def _station_maps(Hq, G, Phi, x):
    """The linear maps of a link station applied to Ritz values x (q_e, dq_e or ddq_e of the link):
    (-(H q_e)^T x, G x (2), Phi x (3)), Hq = H q_e; summed in index order."""
    s0 = s1 = s2 = p0 = p1 = p2 = 0.0
    for i in range(x.size):
        s0 -= Hq[i] * x[i]
        s1 += G[0, i] * x[i]
        s2 += G[1, i] * x[i]
        p0 += Phi[0, i] * x[i]
        p1 += Phi[1, i] * x[i]
        p2 += Phi[2, i] * x[i]
    return s0, s1, s2, p0, p1, p2


@njit(cache=True, inline="always")
def _ritz_sums(qe, dqe, G, Phi, H, Hq):
    """The Ritz sums of a link station: Hq = H qe (written into Hq) and
    (q^T H q, dq^T H dq, rho_1, rho_2, drho_0, drho_1, drho_2, phi_0..2, dphi_0..2) with
    rho_1,2 = G qe, drho = (-(H q)^T dq, G dq), phi = Phi qe, dphi = Phi dqe."""
    ne = qe.size
    for i in range(ne):
        acc = 0.0
        for k in range(ne):
            acc += H[i, k] * qe[k]
        Hq[i] = acc
    dHd = 0.0
    for i in range(ne):
        acc = 0.0
        for k in range(ne):
            acc += H[i, k] * dqe[k]
        dHd += dqe[i] * acc
    mqHq, rho1, rho2, ph0, ph1, ph2 = _station_maps(Hq, G, Phi, qe)     # -(H q)^T q = -q^T H q
    dr0, dr1, dr2, dp0, dp1, dp2 = _station_maps(Hq, G, Phi, dqe)
    return -mqHq, dHd, rho1, rho2, dr0, dr1, dr2, ph0, ph1, ph2, dp0, dp1, dp2


@njit(cache=True, inline="always")
def _slice_turn(A0, w0, al0, ph0, ph1, ph2, dp0, dp1, dp2, ap0, ap1, ap2, S, o_A, o_w, o_al):
    """The rotation part of a link station: slice rotation (theta, -w', v') as Cardan x-y-z angles
    phi relative to the root frame (Rrel, T into S[1:4], S[4:7]), o_A = A0 Rrel, angular velocity
    o_w = w0 + A0 T dphi and angular acceleration o_al = al0 + w0 x (A0 T dphi) + A0 (bias + T ddphi)
    (ddphi = 0: the bias acceleration of _link_point)."""
    Rrel = S[1:4, :3]
    T = S[4:7, :3]
    _cardan_xyz(ph0, ph1, ph2, Rrel, T)
    wr0 = T[0, 0] * dp0 + T[0, 1] * dp1 + T[0, 2] * dp2
    wr1 = T[1, 0] * dp0 + T[1, 1] * dp1 + T[1, 2] * dp2
    wr2 = T[2, 0] * dp0 + T[2, 1] * dp1 + T[2, 2] * dp2
    # bias of omega_rel: (u1 dp0) x u2 dp1 + (u1 dp0 + u2 dp1) x u3 dp2, u1 = e_x
    u20, u21, u22 = T[0, 1], T[1, 1], T[2, 1]
    u30, u31, u32 = T[0, 2], T[1, 2], T[2, 2]
    # e_x x u2 = (0, -u22, u21)
    b0 = 0.0
    b1 = -u22 * dp0 * dp1
    b2 = u21 * dp0 * dp1
    s0 = dp0 + u20 * dp1
    s1 = u21 * dp1
    s2 = u22 * dp1
    b0 += (s1 * u32 - s2 * u31) * dp2 + T[0, 0] * ap0 + T[0, 1] * ap1 + T[0, 2] * ap2
    b1 += (s2 * u30 - s0 * u32) * dp2 + T[1, 0] * ap0 + T[1, 1] * ap1 + T[1, 2] * ap2
    b2 += (s0 * u31 - s1 * u30) * dp2 + T[2, 0] * ap0 + T[2, 1] * ap1 + T[2, 2] * ap2
    aw0 = A0[0, 0] * wr0 + A0[0, 1] * wr1 + A0[0, 2] * wr2
    aw1 = A0[1, 0] * wr0 + A0[1, 1] * wr1 + A0[1, 2] * wr2
    aw2 = A0[2, 0] * wr0 + A0[2, 1] * wr1 + A0[2, 2] * wr2
    o_w[0] = w0[0] + aw0
    o_w[1] = w0[1] + aw1
    o_w[2] = w0[2] + aw2
    o_al[0] = al0[0] + w0[1] * aw2 - w0[2] * aw1 + A0[0, 0] * b0 + A0[0, 1] * b1 + A0[0, 2] * b2
    o_al[1] = al0[1] + w0[2] * aw0 - w0[0] * aw2 + A0[1, 0] * b0 + A0[1, 1] * b1 + A0[1, 2] * b2
    o_al[2] = al0[2] + w0[0] * aw1 - w0[1] * aw0 + A0[2, 0] * b0 + A0[2, 1] * b1 + A0[2, 2] * b2
    _matmul3(A0, Rrel, o_A)


@internal     # not inlined like the others: ~2 % of the recursion for ~30 s less cold compilation
def _link_point(r0, A0, w0, aT0, aR0, qe, dqe, ddqe, xi, G, Phi, H, o_r, o_A, o_w, o_aT, o_aR, S):
    """Slice (or tip) of a link at station xi (eq. (1)): pose, angular velocity and acceleration.

    qe, dqe: the link's elastic coordinates, ddqe their accelerations or an empty array.  With ddqe
    (and the root frame's aT0, aR0 accelerations) o_aT, o_aR are the point's accelerations
    J ddz + dJ/dt dz; without (aT0, aR0 biases) its bias accelerations dJ/dt dz alone.  Outputs must
    not alias the root-frame inputs.  S: scratch (8, max(ne, 3)), left holding what
    _link_jacobians needs: H qe (S[0]), the Cardan rate matrix T (S[4:7]), d = A0 rho (S[7])."""
    Hq = S[0]
    qHq, dHd, rho1, rho2, dr0, dr1, dr2, ph0, ph1, ph2, dp0, dp1, dp2 = _ritz_sums(qe, dqe, G, Phi, H, Hq)
    # A0^T of the point's relative acceleration: (-(H q)^T ddq - dq^T H dq, G ddq); the slice turn's Phi ddq
    ar0, ar1, ar2, ap0, ap1, ap2 = _station_maps(Hq, G, Phi, ddqe)
    ar0 -= dHd
    rho0 = xi - 0.5 * qHq
    # d = A0 rho, A0 drho
    d0 = A0[0, 0] * rho0 + A0[0, 1] * rho1 + A0[0, 2] * rho2
    d1 = A0[1, 0] * rho0 + A0[1, 1] * rho1 + A0[1, 2] * rho2
    d2 = A0[2, 0] * rho0 + A0[2, 1] * rho1 + A0[2, 2] * rho2
    v0 = A0[0, 0] * dr0 + A0[0, 1] * dr1 + A0[0, 2] * dr2
    v1 = A0[1, 0] * dr0 + A0[1, 1] * dr1 + A0[1, 2] * dr2
    v2 = A0[2, 0] * dr0 + A0[2, 1] * dr1 + A0[2, 2] * dr2
    S[7, 0] = d0
    S[7, 1] = d1
    S[7, 2] = d2
    o_r[0] = r0[0] + d0
    o_r[1] = r0[1] + d1
    o_r[2] = r0[2] + d2
    c0 = w0[1] * d2 - w0[2] * d1
    c1 = w0[2] * d0 - w0[0] * d2
    c2 = w0[0] * d1 - w0[1] * d0
    o_aT[0] = (aT0[0] + aR0[1] * d2 - aR0[2] * d1 + w0[1] * c2 - w0[2] * c1 + 2.0 * (w0[1] * v2 - w0[2] * v1)
               + A0[0, 0] * ar0 + A0[0, 1] * ar1 + A0[0, 2] * ar2)
    o_aT[1] = (aT0[1] + aR0[2] * d0 - aR0[0] * d2 + w0[2] * c0 - w0[0] * c2 + 2.0 * (w0[2] * v0 - w0[0] * v2)
               + A0[1, 0] * ar0 + A0[1, 1] * ar1 + A0[1, 2] * ar2)
    o_aT[2] = (aT0[2] + aR0[0] * d1 - aR0[1] * d0 + w0[0] * c1 - w0[1] * c0 + 2.0 * (w0[0] * v1 - w0[1] * v0)
               + A0[2, 0] * ar0 + A0[2, 1] * ar1 + A0[2, 2] * ar2)
    # slice rotation (theta, -w', v') as Cardan x-y-z angles relative to the root frame
    _slice_turn(A0, w0, aR0, ph0, ph1, ph2, dp0, dp1, dp2, ap0, ap1, ap2, S, o_A, o_w, o_aR)


@njit(cache=True, inline="always")
def _link_jacobians(A0, JT0, JR0, col0, ncol, ne, G, Phi, S, o_JT, o_JR):
    """The Jacobians (3, nz) of the link point _link_point has just computed (its scratch S): the
    first ncol columns from the root frame's JT0, JR0 (J_T + J_R x d, J_R), plus the link's own
    columns col0 .. col0 + ne - 1, A0 (-H qe, G) and A0 T Phi."""
    Hq = S[0]
    T = S[4:7, :3]
    d0, d1, d2 = S[7, 0], S[7, 1], S[7, 2]
    for c in range(ncol):
        j0, j1, j2 = JR0[0, c], JR0[1, c], JR0[2, c]
        o_JT[0, c] = JT0[0, c] + j1 * d2 - j2 * d1
        o_JT[1, c] = JT0[1, c] + j2 * d0 - j0 * d2
        o_JT[2, c] = JT0[2, c] + j0 * d1 - j1 * d0
        o_JR[0, c] = j0
        o_JR[1, c] = j1
        o_JR[2, c] = j2
    for i in range(ne):
        g0 = -Hq[i]
        g1 = G[0, i]
        g2 = G[1, i]
        o_JT[0, col0 + i] += A0[0, 0] * g0 + A0[0, 1] * g1 + A0[0, 2] * g2
        o_JT[1, col0 + i] += A0[1, 0] * g0 + A0[1, 1] * g1 + A0[1, 2] * g2
        o_JT[2, col0 + i] += A0[2, 0] * g0 + A0[2, 1] * g1 + A0[2, 2] * g2
        t0 = T[0, 0] * Phi[0, i] + T[0, 1] * Phi[1, i] + T[0, 2] * Phi[2, i]
        t1 = T[1, 0] * Phi[0, i] + T[1, 1] * Phi[1, i] + T[1, 2] * Phi[2, i]
        t2 = T[2, 0] * Phi[0, i] + T[2, 1] * Phi[1, i] + T[2, 2] * Phi[2, i]
        o_JR[0, col0 + i] += A0[0, 0] * t0 + A0[0, 1] * t1 + A0[0, 2] * t2
        o_JR[1, col0 + i] += A0[1, 0] * t0 + A0[1, 1] * t1 + A0[1, 2] * t2
        o_JR[2, col0 + i] += A0[2, 0] * t0 + A0[2, 1] * t1 + A0[2, 2] * t2


class ChainPass(NamedTuple):
    """The chain walk's result: per body b (housings, Gauss slices of every link, payload, in chain
    order) and per link lk; z = (q_A, q_e) the mechanical coordinates (nz columns)."""

    m: np.ndarray             # (nb,) body mass [kg]
    I: np.ndarray             # (nb, 3, 3) world inertia about the COG [kg m^2]
    L: np.ndarray             # (nb, 3, 3) factor with I = L L^T (with Jacobians only)
    r: np.ndarray             # (nb, 3) COG position [m]
    w: np.ndarray             # (nb, 3) angular velocity [rad/s]
    JT: np.ndarray            # (nb, 3, nz) J_T = dr/dz, or (nb, 3, 0): not computed
    JR: np.ndarray            # (nb, 3, nz) J_R = d omega / d dz, or (nb, 3, 0)
    aT: np.ndarray            # (nb, 3) COG acceleration J_T ddz + dJ_T/dt dz [m/s^2] (bias alone: ddz = 0)
    aR: np.ndarray            # (nb, 3) angular acceleration J_R ddz + dJ_R/dt dz [rad/s^2]
    ncol_A: np.ndarray        # (nb,) the body depends on the columns 0 .. ncol_A-1 of z (q_A) ...
    ncol_E: np.ndarray        # (nb,) ... and nj .. nj + ncol_E - 1 (q_e) only
    first: np.ndarray         # (nl,) first body of each link
    root_r: np.ndarray        # (nl, 3) link root position [m]
    root_A: np.ndarray        # (nl, 3, 3) link root orientation (world from root frame)
    ee_r: np.ndarray          # (3,) end-effector point [m]
    ee_A: np.ndarray          # (3, 3) the last tip frame (the end-effector frame)


class WalkScratch(NamedTuple):
    """The chain walk's scratch, allocated once with its ChainPass by _chain_workspace."""

    S: np.ndarray             # (8, max(E, 3)) scratch of _link_point
    qe: np.ndarray            # (E,) one link's q_e, dq_e, ddq_e
    dqe: np.ndarray
    ddqe: np.ndarray
    tmp: np.ndarray           # (3, 3)
    Rq: np.ndarray            # (3, 3) joint rotation
    u: np.ndarray             # (3,) joint axis
    frame: np.ndarray         # (2, 4, 3) current and next frame (the link tip): r, w, aT, aR
    frame_A: np.ndarray       # (2, 3, 3) their orientations
    frame_J: np.ndarray       # (2, 2, 3, nz or 0) their JT, JR


@internal
def _n_bodies(D):
    return D.nj + int(D.l_np.sum()) + 1


@njit(cache=True, inline="always")     # tiny, three callers; as a call it cost chain() ~3 %
def _chain_workspace(D, jacobians):
    """A ChainPass and a WalkScratch for _chain_walk; jacobians False: no J_T, J_R columns (and no L)."""
    nb = _n_bodies(D)
    nl = D.l_L.size
    E = D.l_G.shape[3]
    nc = D.nz if jacobians else 0
    P = ChainPass(np.zeros(nb), np.zeros((nb, 3, 3)), np.zeros((nb, 3, 3)), np.zeros((nb, 3)), np.zeros((nb, 3)),
                  np.zeros((nb, 3, nc)), np.zeros((nb, 3, nc)), np.zeros((nb, 3)), np.zeros((nb, 3)),
                  np.zeros(nb, np.int64), np.zeros(nb, np.int64), np.zeros(nl, np.int64), np.zeros((nl, 3)),
                  np.zeros((nl, 3, 3)), np.zeros(3), np.zeros((3, 3)))
    K = WalkScratch(np.zeros((8, max(E, 3))), np.zeros(E), np.zeros(E), np.zeros(E), np.zeros((3, 3)),
                    np.zeros((3, 3)), np.zeros(3), np.zeros((2, 4, 3)), np.zeros((2, 3, 3)),
                    np.zeros((2, 2, 3, nc)))
    return P, K


# a call from chain() and the root loads (numba-IR inlined into each of its callers, three then, it
# took ~70 s to compile; inlined into chain() alone it saved ~3 % of chain()'s time for ~9 s of compile)
@internal
def _chain_walk(q, dq, ddq, D, P, K):
    """The one forward pass along the chain (issue 15): joint offset -> fixed rotation -> axis
    rotation q_A,j -> housing -> link root -> Gauss slices -> deformed tip (eq. (1)) -> ... ->
    payload and end effector, every body's pose, angular velocity and acceleration into P (a
    ChainPass) with the scratch K, no allocation.

    ddq (n,): the accelerations, so P.aT, P.aR are those of the bodies; an empty array: their bias
    accelerations (ddq = 0).  P.JT of nz columns: the Jacobians J_T, J_R (and L) as well (chain());
    of none: accelerations only (the root loads)."""
    nj = D.nj
    bm, bI, bL, br, bw, bJT, bJR, baT, baR = P.m, P.I, P.L, P.r, P.w, P.JT, P.JR, P.aT, P.aR
    ncA, ncE = P.ncol_A, P.ncol_E
    S, tmp, Rq, u = K.S, K.tmp, K.Rq, K.u
    nc = bJT.shape[2]
    jac = nc > 0
    with_ddq = ddq.size > 0
    # the current frame (r, A, w, JT, JR, aT, aR) and the next (the link tip), swapped at every link
    r, w, aT, aR = K.frame[0, 0], K.frame[0, 1], K.frame[0, 2], K.frame[0, 3]
    r2, w2, aT2, aR2 = K.frame[1, 0], K.frame[1, 1], K.frame[1, 2], K.frame[1, 3]
    A, A2 = K.frame_A[0], K.frame_A[1]
    JT, JR, JT2, JR2 = K.frame_J[0, 0], K.frame_J[0, 1], K.frame_J[1, 0], K.frame_J[1, 1]
    for k in range(3):
        r[k] = w[k] = aT[k] = aR[k] = 0.0
        for c in range(nc):
            JT[k, c] = JR[k, c] = 0.0
    _set_identity3(A)
    e_end = 0
    ib = 0
    for j in range(nj):
        qa = q[nj + j]
        dqa = dq[nj + j]
        ddqa = ddq[nj + j] if with_ddq else 0.0
        _offset(r, A, w, JT, JR, aT, aR, D.j_off[j], nc, r, JT, aT)
        _matmul3(A, D.j_R[j], tmp)
        _copy_mat(tmp, A)
        _matvec(A, D.j_axis[j], u)
        # the axis turns with the parent frame: d/dt u = w x u
        aR[0] += (w[1] * u[2] - w[2] * u[1]) * dqa + u[0] * ddqa
        aR[1] += (w[2] * u[0] - w[0] * u[2]) * dqa + u[1] * ddqa
        aR[2] += (w[0] * u[1] - w[1] * u[0]) * dqa + u[2] * ddqa
        for k in range(3):
            w[k] += u[k] * dqa
        if jac:
            for k in range(3):
                JR[k, j] += u[k]
        _rot_axis_into(D.j_axis[j], qa, Rq)
        _matmul3(A, Rq, tmp)
        _copy_mat(tmp, A)
        # housing j, rigid in the joint frame
        # (a view of P's Jacobians only with them: every view costs reference counts, per sample)
        _offset(r, A, w, JT, JR, aT, aR, D.h_c[j], nc, br[ib], bJT[ib] if jac else JT, baT[ib])
        bm[ib] = D.h_m[j]
        _matmul3(A, D.h_I[j], tmp)
        _matmul3(tmp, A.T, bI[ib])
        if jac:
            _matmul3(A, D.h_L[j], bL[ib])
            _copy_mat(JR, bJR[ib])
        _copy_vec(w, bw[ib])
        _copy_vec(aR, baR[ib])
        ncA[ib] = j + 1
        ncE[ib] = e_end
        ib += 1
        lk = D.j_link[j]
        if lk >= 0:
            _offset(r, A, w, JT, JR, aT, aR, D.l_off[lk], nc, r, JT, aT)
            _copy_vec(r, P.root_r[lk])
            _copy_mat(A, P.root_A[lk])
            P.first[lk] = ib
            e0 = D.l_e0[lk]
            ne = D.l_ne[lk]
            qv = K.qe[:ne]
            dqv = K.dqe[:ne]
            ddqv = K.ddqe[:ne] if with_ddq else K.ddqe[:0]
            for i in range(ne):
                qv[i] = q[2 * nj + e0 + i]
                dqv[i] = dq[2 * nj + e0 + i]
            for i in range(ddqv.size):
                ddqv[i] = ddq[2 * nj + e0 + i]
            col0 = nj + e0
            for k in range(D.l_np[lk]):
                _link_point(r, A, w, aT, aR, qv, dqv, ddqv, D.l_xi[lk, k], D.l_G[lk, k], D.l_Phi[lk, k],
                            D.l_H[lk, k], br[ib], tmp, bw[ib], baT[ib], baR[ib], S)
                if jac:
                    _link_jacobians(A, JT, JR, col0, nc, ne, D.l_G[lk, k], D.l_Phi[lk, k], S, bJT[ib], bJR[ib])
                bm[ib] = D.l_m[lk, k]
                Ik = D.l_I[lk, k]
                for x in range(3):
                    for y in range(3):
                        bI[ib, x, y] = tmp[x, 0] * Ik[0] * tmp[y, 0] + tmp[x, 1] * Ik[1] * tmp[y, 1] \
                            + tmp[x, 2] * Ik[2] * tmp[y, 2]
                    if jac:
                        for y in range(3):
                            bL[ib, x, y] = tmp[x, y] * np.sqrt(Ik[y])
                ncA[ib] = j + 1
                ncE[ib] = e0 + ne
                ib += 1
            _link_point(r, A, w, aT, aR, qv, dqv, ddqv, D.l_L[lk], D.t_G[lk], D.t_Phi[lk], D.t_H[lk],
                        r2, A2, w2, aT2, aR2, S)
            if jac:
                _link_jacobians(A, JT, JR, col0, nc, ne, D.t_G[lk], D.t_Phi[lk], S, JT2, JR2)
            r, r2 = r2, r
            A, A2 = A2, A
            w, w2 = w2, w
            JT, JT2 = JT2, JT
            JR, JR2 = JR2, JR
            aT, aT2 = aT2, aT
            aR, aR2 = aR2, aR
            e_end = e0 + ne
    # payload, rigid in the last tip frame
    _offset(r, A, w, JT, JR, aT, aR, D.p_c, nc, br[ib], bJT[ib] if jac else JT, baT[ib])
    bm[ib] = D.p_m
    _matmul3(A, D.p_I, tmp)
    _matmul3(tmp, A.T, bI[ib])
    if jac:
        _matmul3(A, D.p_L, bL[ib])
        _copy_mat(JR, bJR[ib])
    _copy_vec(w, bw[ib])
    _copy_vec(aR, baR[ib])
    ncA[ib] = nj
    ncE[ib] = e_end
    _matvec(A, D.ee_off, P.ee_r)
    for k in range(3):
        P.ee_r[k] += r[k]
    _copy_mat(A, P.ee_A)


@kernel
def chain(q, dq, D):
    """Forward pass over the chain at state (q, dq) = ((q_M, q_A, q_e), ...) with the Jacobians.

    Returns a ChainPass (m, I, L, r, w, JT, JR, aT, aR, ncol_A, ncol_E, first, root_r, root_A, ee_r, ee_A):
    per body b: mass m[b], world inertia I[b] (about its COG) and a factor L[b] with I = L L^T,
    COG position r[b], angular velocity
    w[b], Jacobians JT[b], JR[b] (3, nz) and bias accelerations aT[b], aR[b]; the body depends on the
    columns 0..ncolA[b]-1 (q_A) and nj..nj+ncolE[b]-1 (q_e) of z only.  Link roots: first body index,
    root position and orientation.  ee_r, ee_A: end-effector point and the last tip frame.
    """
    P, K = _chain_workspace(D, True)
    _chain_walk(q, dq, q[:0], D, P, K)
    return P


class CentreLine(NamedTuple):
    """Points along the robot at one state (chain() at zero velocity), for drawing it."""

    links: list               # per link (n_slices + 2, 3): root, Gauss-slice COGs, deformed tip
    housings: np.ndarray      # (nj, 3) housing COGs
    ee_m: np.ndarray          # (3,) end-effector point
    segments: np.ndarray      # (k, 2, 3) rigid connectors: base or previous tip -> housing -> link root,
    #                           last tip -> end effector


def _link_tips(D, root_r, root_A, qe_all):
    """Tip of every link from its root frame: r = r_root + A_root (L - q^T H q / 2, v(L), w(L)), eq. (1)."""
    tips = np.empty_like(root_r)
    for lk in range(D.l_L.size):
        e0, ne = int(D.l_e0[lk]), int(D.l_ne[lk])
        qe = qe_all[e0:e0 + ne]
        G = D.t_G[lk, :, :ne]
        rho = np.array([D.l_L[lk] - 0.5 * qe @ (D.t_H[lk, :ne, :ne] @ qe), G[0] @ qe, G[1] @ qe])
        tips[lk] = root_r[lk] + root_A[lk] @ rho
    return tips


def centre_line(q, D) -> CentreLine:
    """The CentreLine of the robot at q = (q_M, q_A, q_e) (ModelData D)."""
    nj = D.nj
    c = chain(q, np.zeros_like(q), D)
    br, first, root_r, root_A, ee_r = c.r, c.first, c.root_r, c.root_A, c.ee_r
    tips = _link_tips(D, root_r, root_A, q[2 * nj:])
    links = [np.vstack([root_r[lk], br[first[lk]:first[lk] + D.l_np[lk]], tips[lk]]) for lk in range(D.l_L.size)]
    # housings are the first body of each joint in chain order (joint j's housing precedes its link)
    hidx, segs, ib, prev = [], [], 0, np.zeros(3)
    for j in range(nj):
        hidx.append(ib)
        segs.append((prev, br[ib]))
        prev = br[ib]
        ib += 1
        lk = D.j_link[j]
        if lk >= 0:
            segs.append((prev, root_r[lk]))
            prev = tips[lk]
            ib += int(D.l_np[lk])
    segs.append((prev, ee_r))
    return CentreLine(links, br[hidx], ee_r, np.array(segs))

