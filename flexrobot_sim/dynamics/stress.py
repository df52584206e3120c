"""Stress recovery at the link roots (paper section 4.2, xi_crit = 0, Fig. 1 right).

Section loads from the dynamic equilibrium of everything outboard of the root cut (the link's
slices, the following joints, links and the payload), with the accelerations of the simulation:

    F = sum_b m_b (g - a_b),   M = sum_b [ (r_b - r_root) x m_b (g - a_b) - (I_b alpha_b + w_b x I_b w_b) ]

in the root frame: (N, Qy, Qz, Mx, My, Mz) = (F_x, F_y, F_z, M_x, M_y, M_z), the resultants on the
positive cut face (outward normal +x) as section.py defines them.  This converges faster with the
number of shape functions than the curvature form (M_z = E I_z v''(0), M_y = -E I_y w''(0),
M_x = G I_t theta'(0), also offered by `curvature_loads`), and it includes the axial force N,
which the axially rigid Ritz model has no coordinate for.  Normal and shear stresses at the
section's stress points then follow from section.stresses.
"""

import numpy as np
from numba import njit

from .jit import kernel
from .kinematics import _chain_walk, _chain_workspace, chain

LOAD_NAMES = ("N", "Qy", "Qz", "Mx", "My", "Mz")


# inlined into its one caller (one LLVM module less to optimise, issue 17); the walk stays a call
# (inlining both into root_loads_series cost ~70 s of cold compile)
@njit(cache=True, inline="always")
def _root_loads_one(q, v, acc, D, P, K, F, Mo, out):
    """Section loads (nl, 6) of one sample into out; P, K: kinematics._chain_workspace without
    Jacobians, F, Mo: (nl, 3) scratch for the world-frame resultants."""
    _chain_walk(q, v, acc, D, P, K)
    bm, bI, br, bw, ba, bal, first, root_r = P.m, P.I, P.r, P.w, P.aT, P.aR, P.first, P.root_r
    nl = first.size
    g = D.g
    for lk in range(nl):
        for k in range(3):
            F[lk, k] = Mo[lk, k] = 0.0
    for b in range(bm.size):
        if nl == 0 or b < first[0]:
            continue
        m = bm[b]
        f0 = m * (g[0] - ba[b, 0])
        f1 = m * (g[1] - ba[b, 1])
        f2 = m * (g[2] - ba[b, 2])
        w0, w1, w2 = bw[b, 0], bw[b, 1], bw[b, 2]
        l0, l1, l2 = bal[b, 0], bal[b, 1], bal[b, 2]
        Iw0 = bI[b, 0, 0] * w0 + bI[b, 0, 1] * w1 + bI[b, 0, 2] * w2
        Iw1 = bI[b, 1, 0] * w0 + bI[b, 1, 1] * w1 + bI[b, 1, 2] * w2
        Iw2 = bI[b, 2, 0] * w0 + bI[b, 2, 1] * w1 + bI[b, 2, 2] * w2
        dL0 = bI[b, 0, 0] * l0 + bI[b, 0, 1] * l1 + bI[b, 0, 2] * l2 + w1 * Iw2 - w2 * Iw1
        dL1 = bI[b, 1, 0] * l0 + bI[b, 1, 1] * l1 + bI[b, 1, 2] * l2 + w2 * Iw0 - w0 * Iw2
        dL2 = bI[b, 2, 0] * l0 + bI[b, 2, 1] * l1 + bI[b, 2, 2] * l2 + w0 * Iw1 - w1 * Iw0
        for lk in range(nl):
            if b < first[lk]:
                continue
            d0 = br[b, 0] - root_r[lk, 0]
            d1 = br[b, 1] - root_r[lk, 1]
            d2 = br[b, 2] - root_r[lk, 2]
            F[lk, 0] += f0
            F[lk, 1] += f1
            F[lk, 2] += f2
            Mo[lk, 0] += d1 * f2 - d2 * f1 - dL0
            Mo[lk, 1] += d2 * f0 - d0 * f2 - dL1
            Mo[lk, 2] += d0 * f1 - d1 * f0 - dL2
    root_A = P.root_A
    for lk in range(nl):
        for k in range(3):
            out[lk, k] = root_A[lk, 0, k] * F[lk, 0] + root_A[lk, 1, k] * F[lk, 1] + root_A[lk, 2, k] * F[lk, 2]
            out[lk, 3 + k] = (root_A[lk, 0, k] * Mo[lk, 0] + root_A[lk, 1, k] * Mo[lk, 1]
                              + root_A[lk, 2, k] * Mo[lk, 2])


@kernel
def root_loads_series(Q, V, ACC, D):
    """Section loads (n, n_links, 6) at every link root for the samples (Q, V, ACC) (n, n_q), and
    the end-effector pose the same walk passes by: position (n, 3) [m] and frame (n, 3, 3) (as
    end_effector.end_effector_pose_series; a simulation takes its actual path from here)."""
    n = Q.shape[0]
    nl = D.l_L.size
    out = np.zeros((n, nl, 6))
    ee_r = np.empty((n, 3))
    ee_A = np.empty((n, 3, 3))
    P, K = _chain_workspace(D, False)        # one workspace for the whole series
    F = np.zeros((nl, 3))
    Mo = np.zeros((nl, 3))
    for i in range(n):
        _root_loads_one(Q[i], V[i], ACC[i], D, P, K, F, Mo, out[i])
        for a in range(3):
            ee_r[i, a] = P.ee_r[a]
            for b in range(3):
                ee_A[i, a, b] = P.ee_A[a, b]
    return out, ee_r, ee_A


def axial_extension(model, q, v, acc, link: int) -> float:
    """Axial elongation (m) of link `link` (0-based) from its axial force distribution N(xi):
    u(L) = int_0^L N / (E A) dxi; with the slice loads f_k at the Gauss stations and the tip load
    F_tip this integral is exactly sum_k xi_k f_k + L F_tip (the axially rigid model has no axial
    coordinate, so this is the recovered extension)."""
    D = model.data
    lk = int(link)
    c = chain(np.asarray(q, float), np.asarray(v, float), D)     # numpy over chain(): no kernel of its own
    b0 = int(c.first[lk])
    ddz = np.asarray(acc, float)[D.nj:]
    a = np.einsum("bij,j->bi", c.JT[b0:], ddz) + c.aT[b0:]        # outboard bodies' accelerations
    fx = c.m[b0:] * ((D.g - a) @ c.root_A[lk][:, 0])               # their axial loads m (g - a) . x_root
    k = np.arange(fx.size)
    npts = int(D.l_np[lk])
    xi = np.where(k < npts, D.l_xi[lk, np.minimum(k, npts - 1)], D.l_L[lk])
    total = float(xi @ fx)
    return float(total / model.links[link].EA_n)


def curvature_loads(model, Q) -> np.ndarray:
    """Root section moments and shears from the Ritz curvature (n, n_links, 6); N is 0 (no axial
    coordinate): Mz = EI_z v''(0), My = -EI_y w''(0), Mx = GI_t theta'(0), Qy = -EI_z v'''(0),
    Qz = -EI_y w'''(0) (sign convention of section.py: dMy/dx = Qz, dMz/dx = -Qy)."""
    Q = np.atleast_2d(np.asarray(Q, float))
    nj = model.nj
    out = np.zeros((Q.shape[0], len(model.links), 6))
    e0 = 0
    for lk, t in enumerate(model.links):
        qe = Q[:, 2 * nj + e0:2 * nj + e0 + t.ne]
        c = qe @ t.root_curv.T          # v''(0), w''(0), theta'(0), v'''(0), w'''(0)
        out[:, lk, 1] = -t.EI_z * c[:, 3]
        out[:, lk, 2] = -t.EI_y * c[:, 4]
        out[:, lk, 3] = t.GI_t * c[:, 2]
        out[:, lk, 4] = -t.EI_y * c[:, 1]
        out[:, lk, 5] = t.EI_z * c[:, 0]
        e0 += t.ne
    return out


def stresses(robot, loads) -> tuple[list[str], np.ndarray, np.ndarray, dict]:
    """Stress points of every link root: names 'link<i>.root.<point>', sigma and tau (n, n_points)
    from the section loads (n, n_links, 6), and point -> material name."""
    names, sig, tau, mats = [], [], [], {}
    for lk, link in enumerate(robot.links):
        s, t = link.section.stresses_of_loads(loads[:, lk, :])
        for p in link.section.point_names:
            name = f"{link.name}.root.{p}"
            names.append(name)
            mats[name] = link.material.name
        sig.append(s)
        tau.append(t)
    n = loads.shape[0]
    if not sig:
        return names, np.zeros((n, 0)), np.zeros((n, 0)), mats
    return names, np.concatenate(sig, axis=1), np.concatenate(tau, axis=1), mats
