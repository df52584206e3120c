"""The undeformed robot: q_e = 0, straight links, the link masses lumped at mid-length.

The controller's gravity compensation holds this robot (paper sec. 3.1: PD control with the
gravity torques of the rigid robot at the desired pose), and the quality criteria compare the
elastic robot with it (sec. 3.2: the desired end-effector path is the rigid robot's at q_d(t), the
deflection the structure causes is the difference to the rigid robot at the actual q_A).  One walk
along its chain (_rigid_walk: kinematics._chain_walk's joint and link offsets and rotations, without
the Ritz terms) gives both, in one kernel over the poses (_rigid_series).
"""

import numpy as np
from numba import njit

from .jit import kernel
from .kinematics import _copy_mat, _matmul3, _matvec, _rot_axis_into, _set_identity3

__all__ = ["gravity_torques", "gravity_torques_series", "rigid_end_effector_pose_series"]


# inlined into its one caller; as a call (with views of a scratch array) it took 2.4x as long per pose
@njit(cache=True, inline="always")
def _rigid_walk(q_joint, D, pj, uj, mr, mm, A, tmp, R):
    """The undeformed robot (q_e = 0: straight links, tip frame = root frame) at link angles q_joint,
    the chain of kinematics._chain_walk without the elastic terms.  Writes per joint j its position p_j and
    axis u_j (world, pj, uj (nj, 3)) and the mass mm and mass moment mr = sum m r of its housing and
    link (straight: mass at mid-length; index nj: the payload; (nj + 1,), (nj + 1, 3)); leaves the
    last tip frame in A (3, 3) and returns its origin (r0, r1, r2).  tmp, R: (3, 3) scratch."""
    nj = D.nj
    for b in range(nj + 1):
        mm[b] = 0.0
        for k in range(3):
            mr[b, k] = 0.0
    _set_identity3(A)
    r0 = r1 = r2 = 0.0
    for j in range(nj):
        off = D.j_off[j]
        r0 += A[0, 0] * off[0] + A[0, 1] * off[1] + A[0, 2] * off[2]
        r1 += A[1, 0] * off[0] + A[1, 1] * off[1] + A[1, 2] * off[2]
        r2 += A[2, 0] * off[0] + A[2, 1] * off[1] + A[2, 2] * off[2]
        _matmul3(A, D.j_R[j], tmp)
        _copy_mat(tmp, A)
        _matvec(A, D.j_axis[j], uj[j])
        pj[j, 0], pj[j, 1], pj[j, 2] = r0, r1, r2
        _rot_axis_into(D.j_axis[j], q_joint[j], R)
        _matmul3(A, R, tmp)
        _copy_mat(tmp, A)
        hc = D.h_c[j]
        hm = D.h_m[j]
        mm[j] += hm
        mr[j, 0] += hm * (r0 + (A[0, 0] * hc[0] + A[0, 1] * hc[1] + A[0, 2] * hc[2]))
        mr[j, 1] += hm * (r1 + (A[1, 0] * hc[0] + A[1, 1] * hc[1] + A[1, 2] * hc[2]))
        mr[j, 2] += hm * (r2 + (A[2, 0] * hc[0] + A[2, 1] * hc[1] + A[2, 2] * hc[2]))
        lk = D.j_link[j]
        if lk >= 0:
            off = D.l_off[lk]
            r0 += A[0, 0] * off[0] + A[0, 1] * off[1] + A[0, 2] * off[2]
            r1 += A[1, 0] * off[0] + A[1, 1] * off[1] + A[1, 2] * off[2]
            r2 += A[2, 0] * off[0] + A[2, 1] * off[1] + A[2, 2] * off[2]
            mL = 0.0
            for k in range(D.l_np[lk]):
                mL += D.l_m[lk, k]
            L = D.l_L[lk]
            mm[j] += mL
            mr[j, 0] += mL * (r0 + 0.5 * L * A[0, 0])
            mr[j, 1] += mL * (r1 + 0.5 * L * A[1, 0])
            mr[j, 2] += mL * (r2 + 0.5 * L * A[2, 0])
            r0 += L * A[0, 0]
            r1 += L * A[1, 0]
            r2 += L * A[2, 0]
    pc = D.p_c
    mm[nj] = D.p_m
    mr[nj, 0] = D.p_m * (r0 + (A[0, 0] * pc[0] + A[0, 1] * pc[1] + A[0, 2] * pc[2]))
    mr[nj, 1] = D.p_m * (r1 + (A[1, 0] * pc[0] + A[1, 1] * pc[1] + A[1, 2] * pc[2]))
    mr[nj, 2] = D.p_m * (r2 + (A[2, 0] * pc[0] + A[2, 1] * pc[1] + A[2, 2] * pc[2]))
    return r0, r1, r2


@kernel
def _rigid_series(Qj, D, tau, ee_r, ee_A):
    """Per pose Qj[i] (n, nj) of the undeformed robot: the gravity torques tau[i] (nj,)
    tau_j = -u_j . sum_{b outboard of j} (r_b - p_j) x m_b g, the end-effector point
    ee_r[i] = r_tip + A_tip p_ee and frame ee_A[i] = A_tip."""
    nj = D.nj
    pj, uj, mr, mm = np.zeros((nj, 3)), np.zeros((nj, 3)), np.zeros((nj + 1, 3)), np.zeros(nj + 1)
    A, tmp, R = np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3))
    g = D.g
    e = D.ee_off
    for i in range(Qj.shape[0]):
        r0, r1, r2 = _rigid_walk(Qj[i], D, pj, uj, mr, mm, A, tmp, R)
        for j in range(nj):
            M = 0.0
            s0 = s1 = s2 = 0.0
            for b in range(j, nj + 1):
                M += mm[b]
                s0 += mr[b, 0]
                s1 += mr[b, 1]
                s2 += mr[b, 2]
            c0 = s0 - M * pj[j, 0]
            c1 = s1 - M * pj[j, 1]
            c2 = s2 - M * pj[j, 2]
            # tau_j = -u . (c x g)
            cx = c1 * g[2] - c2 * g[1]
            cy = c2 * g[0] - c0 * g[2]
            cz = c0 * g[1] - c1 * g[0]
            tau[i, j] = -(uj[j, 0] * cx + uj[j, 1] * cy + uj[j, 2] * cz)
        ee_r[i, 0] = r0 + (A[0, 0] * e[0] + A[0, 1] * e[1] + A[0, 2] * e[2])
        ee_r[i, 1] = r1 + (A[1, 0] * e[0] + A[1, 1] * e[1] + A[1, 2] * e[2])
        ee_r[i, 2] = r2 + (A[2, 0] * e[0] + A[2, 1] * e[1] + A[2, 2] * e[2])
        for a in range(3):
            for b in range(3):
                ee_A[i, a, b] = A[a, b]


def _series(Qj, D):
    Qj = np.ascontiguousarray(np.atleast_2d(Qj), dtype=float)
    n = Qj.shape[0]
    out = (np.empty_like(Qj), np.empty((n, 3)), np.empty((n, 3, 3)))
    _rigid_series(Qj, D, *out)
    return out


def gravity_torques_series(Qj, D):
    """Joint torques (n, nj) holding the undeformed robot against gravity at each pose of Qj (n, nj)."""
    return _series(Qj, D)[0]


def gravity_torques(q_joint, D):
    """Joint torques (nj,) holding the undeformed robot at q_joint against gravity."""
    return _series(q_joint, D)[0][0]


def rigid_end_effector_pose_series(Qj, D):
    """(r_m (n, 3), R (n, 3, 3)): end-effector point [m] and frame of the undeformed robot at each
    pose of Qj (n, nj); the pose of end_effector.end_effector_pose_series at q_e = 0."""
    _, r_m, R = _series(Qj, D)
    return r_m, R
