"""Equations of motion of the elastic robot, M(q) ddq + h(q, dq) = Q(q, dq, tau), direct Ritz form.

Coordinates q = (q_M (nj), q_A (nj), q_e (ne)): motor angles (output side), link-side joint angles,
and the Ritz coordinates of all links (per link (q_v, q_w, q_theta), paper eq. (1)).

    M = blockdiag(J_M i_G^2, M_zz(z)),  M_zz = sum_b m J_T^T J_T + J_R^T I J_R   (z = (q_A, q_e))
    h_z = sum_b J_T^T m (a_T - g) + J_R^T (I a_R + omega x I omega)        (bias + gravity)
    Q_M = tau_motor - tau_gear,  Q_A = tau_gear,  Q_e = -K_el q_e - D_el dq_e,
    tau_gear = c (q_M - q_A) + d (dq_M - dq_A),  D_el = beta K_el (stiffness-proportional),

with the sums over the mass elements of kinematics.chain (housings, Gauss slices of every link,
payload).  The projection equation with exact Jacobians and bias accelerations equals Lagrange's
equations of T = 1/2 dq^T M dq, so the model conserves T + V (V: gravity, K_el, gear springs).
Geometric stiffening enters through the foreshortening term of the slice positions (link.py).

Interface for alternative forward dynamics (e.g. the O(n) recursion): `mass_and_rhs(q, dq, tau, D)`
returns (M, rhs) with M ddq = rhs (a numba kernel), `accelerations(q, dq, tau, D)` returns ddq (its
LAPACK solve); both on the ModelData arrays built by `build_model(robot)`.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

import numpy as np
from numba import njit

from .end_effector import end_effector, end_effector_series
from .gearbox import gear_torque
from .jit import internal, kernel
from .kinematics import chain
from .link import LinkTables, build_link_tables

# Model data glossary (issue 15): every ModelData field, (symbol, meaning, unit, paper equation or
# section).  Frames: "joint frame" = the frame of joint j after its rotation q_A,j; "tip frame" = the
# deformed tip frame of the link before (the world frame for j = 0); E = the largest ne of a link,
# P = the largest slice count.  Per-link tables are zero-padded to E and P.  README "Model data
# glossary" prints the same table (test/test_chain_walk.py checks they agree).
GLOSSARY = {
    "nj": ("n_j", "number of joints (motor-gearbox units)", "-", "sec. 2"),
    "nz": ("n_z", "mechanical coordinates z = (q_A, q_e): nj + ne", "-", "sec. 2"),
    "n": ("n", "all coordinates q = (q_M, q_A, q_e): 2 nj + ne", "-", "sec. 2"),
    "j_off": ("r_j", "(nj, 3) joint position in the previous tip frame", "m", "Fig. 3"),
    "j_R": ("R_j", "(nj, 3, 3) fixed rotation of the joint frame before q_A,j", "-", "Fig. 3"),
    "j_axis": ("u_j", "(nj, 3) unit joint axis in the turned joint frame", "-", "Fig. 3"),
    "j_link": ("-", "(nj,) index of the link joint j carries, -1 for none", "-", "-"),
    "h_m": ("m_H", "(nj,) housing mass", "kg", "sec. 2.1"),
    "h_c": ("c_H", "(nj, 3) housing COG in the joint frame", "m", "sec. 2.1"),
    "h_I": ("I_H", "(nj, 3, 3) housing inertia about its COG, joint frame", "kg m^2", "sec. 2.1"),
    "h_L": ("L_H", "(nj, 3, 3) factor with I_H = L_H L_H^T (mass matrix as B^T B)", "kg^0.5 m", "-"),
    "l_off": ("r_L", "(nl, 3) link root (clamp) in the joint frame", "m", "Fig. 1"),
    "l_e0": ("-", "(nl,) index of the link's first Ritz coordinate within q_e", "-", "eq. (1)"),
    "l_ne": ("n_e", "(nl,) Ritz coordinates of the link, ordered (q_v, q_w, q_theta)", "-", "eq. (1)"),
    "l_np": ("-", "(nl,) Gauss slices of the link", "-", "sec. 2.2"),
    "l_L": ("L", "(nl,) link length", "m", "Fig. 1"),
    "l_xi": ("xi_k", "(nl, P) slice stations along the link", "m", "sec. 2.2"),
    "l_m": ("m_k", "(nl, P) slice masses rho A w_k", "kg", "sec. 2.2"),
    "l_I": ("I_k", "(nl, P, 3) slice principal inertias (x, y, z) in the slice frame", "kg m^2", "sec. 2.2"),
    "l_G": ("G_k", "(nl, P, 2, E) slice displacement (v, w) = G_k q_e", "m per unit q_e", "eq. (1)"),
    "l_Phi": ("Phi_k", "(nl, P, 3, E) slice rotation (theta, -w', v') = Phi_k q_e", "rad per unit q_e",
              "eq. (1)"),
    "l_H": ("H_k", "(nl, P, E, E) foreshortening, axial shift u = -1/2 q_e^T H_k q_e", "1/m", "eq. (1)"),
    "t_G": ("G_t", "(nl, 2, E) G at the tip xi = L", "m per unit q_e", "eq. (1)"),
    "t_Phi": ("Phi_t", "(nl, 3, E) Phi at the tip (the next joint turns with it)", "rad per unit q_e",
              "eq. (1)"),
    "t_H": ("H_t", "(nl, E, E) H at the tip", "1/m", "eq. (1)"),
    "p_m": ("m_P", "payload mass", "kg", "sec. 2"),
    "p_c": ("c_P", "(3,) payload COG in the last tip frame", "m", "sec. 2"),
    "p_I": ("I_P", "(3, 3) payload inertia about its COG, last tip frame", "kg m^2", "sec. 2"),
    "p_L": ("L_P", "(3, 3) factor with I_P = L_P L_P^T", "kg^0.5 m", "-"),
    "ee_off": ("p_ee", "(3,) end-effector point in the last tip frame", "m", "sec. 3.3"),
    "g": ("g", "(3,) gravity in the world frame", "m/s^2", "-"),
    "c": ("c", "(nj,) gear stiffness", "N m/rad", "sec. 2.1"),
    "d": ("d", "(nj,) gear damping", "N m s/rad", "sec. 2.1"),
    "rotor": ("J_M i_G^2", "(nj,) rotor inertia referred to the output side", "kg m^2", "sec. 2.1"),
    "K_el": ("K_el", "(ne, ne) block-diagonal link stiffness matrix", "N/m, N m/rad", "eq. (2)"),
    "D_el": ("D_el", "(ne, ne) link damping beta K_el (stiffness-proportional)", "N s/m", "sec. 2.2"),
}

ModelData = namedtuple("ModelData", [
    "nj", "nz", "n", "j_off", "j_R", "j_axis", "j_link", "h_m", "h_c", "h_I", "h_L",
    "l_off", "l_e0", "l_ne", "l_np", "l_L", "l_xi", "l_m", "l_I", "l_G", "l_Phi", "l_H",
    "t_G", "t_Phi", "t_H", "p_m", "p_c", "p_I", "p_L", "ee_off", "g",
    "c", "d", "rotor", "K_el", "D_el",
])


@dataclass
class Model:
    """The assembled model of a robot: numba arrays plus names and the link tables."""

    data: ModelData
    links: list[LinkTables]
    joint_names: list[str]
    elastic_names: list[str]

    @property
    def nj(self) -> int:
        return self.data.nj

    @property
    def ne(self) -> int:
        return self.data.nz - self.data.nj

    @property
    def n(self) -> int:
        return self.data.n

    def coordinate_names(self) -> list[str]:
        return ([f"{j}.q_M" for j in self.joint_names] + [f"{j}.q_A" for j in self.joint_names]
                + list(self.elastic_names))

    def mass_and_rhs(self, q, dq, tau_motor):
        return mass_and_rhs(np.asarray(q, float), np.asarray(dq, float), np.asarray(tau_motor, float), self.data)

    def accelerations(self, q, dq, tau_motor):
        return accelerations(np.asarray(q, float), np.asarray(dq, float), np.asarray(tau_motor, float), self.data)

    def energy(self, q, dq):
        """(kinetic, potential) energy in J; potential = gravity + link strain + gear springs."""
        return energy(np.asarray(q, float), np.asarray(dq, float), self.data)

    def end_effector(self, q):
        return end_effector(np.ascontiguousarray(q, dtype=float), self.data)

    def end_effector_series(self, Q):
        return end_effector_series(np.ascontiguousarray(Q, dtype=float), self.data)

    def rigid_state(self, q_joint):
        """q with q_M = q_A = q_joint and q_e = 0."""
        q = np.zeros(self.n)
        q[:self.nj] = q_joint
        q[self.nj:2 * self.nj] = q_joint
        return q


def _sqrt_inertia(I):
    """A factor L with I = L L^T (principal axes scaled by sqrt of the principal moments)."""
    lam, V = np.linalg.eigh(np.asarray(I, float))
    return V * np.sqrt(np.clip(lam, 0.0, None))


def build_model(robot, *, stiffening: bool | None = None) -> Model:
    """Assemble the model arrays of a Robot (robot.py)."""
    sim = robot.sim
    stiff = sim.geometric_stiffening if stiffening is None else stiffening
    tables = []
    for lk in robot.links:
        s, m = lk.section, lk.material
        tables.append(build_link_tables(
            L_m=lk.length_m, area_m2=s.area_m2, I_y_m4=s.I_y_m4, I_z_m4=s.I_z_m4, I_t_m4=s.I_t_m4,
            E_pa=m.E_pa, G_pa=m.G_pa, density_kg_m3=m.density_kg_m3, n_v=lk.shapes.n_v, n_w=lk.shapes.n_w,
            n_t=lk.shapes.n_t, kind=lk.shapes.kind, n_quad=sim.quadrature_points, stiffening=stiff,
            rotary_inertia=sim.rotary_inertia, damping_ratio=sim.structural_damping))
    nj = len(robot.joints)
    nl = len(tables)
    ne_l = [t.ne for t in tables]
    ne = int(sum(ne_l))
    E = max(ne_l + [1])
    P = max([t.xi.size for t in tables] + [1])
    j_link = np.full(nj, -1, np.int64)
    for i, lk in enumerate(robot.links):
        j_link[lk.joint] = i
    l_e0 = np.zeros(nl, np.int64)
    l_e0[1:] = np.cumsum(ne_l)[:-1] if nl > 1 else []
    l_xi = np.zeros((nl, P))
    l_m = np.zeros((nl, P))
    l_I = np.zeros((nl, P, 3))
    l_G = np.zeros((nl, P, 2, E))
    l_Phi = np.zeros((nl, P, 3, E))
    l_H = np.zeros((nl, P, E, E))
    t_G = np.zeros((nl, 2, E))
    t_Phi = np.zeros((nl, 3, E))
    t_H = np.zeros((nl, E, E))
    K = np.zeros((ne, ne))
    Dm = np.zeros((ne, ne))
    names = []
    for i, t in enumerate(tables):
        k, e = t.xi.size, t.ne
        l_xi[i, :k] = t.xi
        l_m[i, :k] = t.m
        l_I[i, :k] = t.I
        l_G[i, :k, :, :e] = t.G
        l_Phi[i, :k, :, :e] = t.Phi
        l_H[i, :k, :e, :e] = t.H
        t_G[i, :, :e] = t.tip_G
        t_Phi[i, :, :e] = t.tip_Phi
        t_H[i, :e, :e] = t.tip_H
        s = slice(l_e0[i], l_e0[i] + e)
        K[s, s] = t.K_el
        Dm[s, s] = t.beta_s * t.K_el
        names += ([f"link{i + 1}.v{n + 1}" for n in range(t.n_v)] + [f"link{i + 1}.w{n + 1}" for n in range(t.n_w)]
                  + [f"link{i + 1}.theta{n + 1}" for n in range(t.n_t)])
    J = robot.joints
    links = robot.links
    l_off = np.array([lk.offset_m for lk in links]).reshape(nl, 3)
    data = ModelData(
        nj=nj, nz=nj + ne, n=2 * nj + ne,
        j_off=np.array([j.offset_m for j in J]), j_R=np.array([j.rotation for j in J]),
        j_axis=np.array([j.axis for j in J]), j_link=j_link,
        h_m=np.array([j.housing.mass_kg for j in J]), h_c=np.array([j.housing.cog_m for j in J]),
        h_I=np.array([j.housing.inertia_kgm2 for j in J]),
        h_L=np.array([_sqrt_inertia(j.housing.inertia_kgm2) for j in J]),
        l_off=l_off, l_e0=l_e0, l_ne=np.array(ne_l, np.int64).reshape(nl),
        l_np=np.array([t.xi.size for t in tables], np.int64).reshape(nl),
        l_L=np.array([t.L_m for t in tables]).reshape(nl), l_xi=l_xi, l_m=l_m, l_I=l_I, l_G=l_G,
        l_Phi=l_Phi, l_H=l_H, t_G=t_G, t_Phi=t_Phi, t_H=t_H,
        p_m=float(robot.payload.mass_kg), p_c=np.array(robot.payload.cog_m, float),
        p_I=np.array(robot.payload.inertia_kgm2, float), p_L=_sqrt_inertia(robot.payload.inertia_kgm2),
        ee_off=np.array(robot.ee_offset_m, float),
        g=np.array(robot.gravity_m_s2, float),
        c=np.array([j.gearbox.stiffness_nm_rad for j in J]), d=np.array([j.gearbox.damping_nms_rad for j in J]),
        rotor=np.array([j.gearbox.reflected_inertia_kgm2 for j in J]), K_el=K, D_el=Dm)
    return Model(data=data, links=tables, joint_names=[j.name for j in J], elastic_names=names)


@internal
def _cog_force(m, I, w, aT, aR, g):
    """Inertial force minus gravity of a mass element at its COG, (f, n) = (m (a_T - g),
    I a_R + w x I w) (the projection equation's per-body term), as six scalars."""
    f0 = m * (aT[0] - g[0])
    f1 = m * (aT[1] - g[1])
    f2 = m * (aT[2] - g[2])
    Iw0 = I[0, 0] * w[0] + I[0, 1] * w[1] + I[0, 2] * w[2]
    Iw1 = I[1, 0] * w[0] + I[1, 1] * w[1] + I[1, 2] * w[2]
    Iw2 = I[2, 0] * w[0] + I[2, 1] * w[1] + I[2, 2] * w[2]
    n0 = I[0, 0] * aR[0] + I[0, 1] * aR[1] + I[0, 2] * aR[2] + w[1] * Iw2 - w[2] * Iw1
    n1 = I[1, 0] * aR[0] + I[1, 1] * aR[1] + I[1, 2] * aR[2] + w[2] * Iw0 - w[0] * Iw2
    n2 = I[2, 0] * aR[0] + I[2, 1] * aR[1] + I[2, 2] * aR[2] + w[0] * Iw1 - w[1] * Iw0
    return f0, f1, f2, n0, n1, n2


@njit(cache=True, inline="always")     # into mass_and_rhs, its one kernel caller: one LLVM module less
def mechanical_mass_and_bias(q, dq, D):
    """M_zz (nz, nz) and h_z (nz,) (inertial bias minus gravity) of the mechanical coordinates z.

    M_zz = B^T B with the rows sqrt(m) J_T and L^T J_R of every body (I = L L^T), one BLAS product.
    """
    nj = D.nj
    nz = D.nz
    c = chain(q, dq, D)
    bm, bI, bL, bw, bJT, bJR, baT, baR, ncA, ncE = c.m, c.I, c.L, c.w, c.JT, c.JR, c.aT, c.aR, c.ncol_A, c.ncol_E
    nb = bm.size
    B = np.zeros((6 * nb, nz))
    h = np.zeros(nz)
    g = D.g
    for b in range(nb):
        sm = np.sqrt(bm[b])
        JT = bJT[b]
        JR = bJR[b]
        L = bL[b]
        f0, f1, f2, r0, r1, r2 = _cog_force(bm[b], bI[b], bw[b], baT[b], baR[b], g)
        row = 6 * b
        for part in range(2):
            c_lo = 0 if part == 0 else nj
            c_hi = ncA[b] if part == 0 else nj + ncE[b]
            for c in range(c_lo, c_hi):
                j0, j1, j2 = JT[0, c], JT[1, c], JT[2, c]
                k0, k1, k2 = JR[0, c], JR[1, c], JR[2, c]
                h[c] += j0 * f0 + j1 * f1 + j2 * f2 + k0 * r0 + k1 * r1 + k2 * r2
                B[row, c] = sm * j0
                B[row + 1, c] = sm * j1
                B[row + 2, c] = sm * j2
                B[row + 3, c] = L[0, 0] * k0 + L[1, 0] * k1 + L[2, 0] * k2
                B[row + 4, c] = L[0, 1] * k0 + L[1, 1] * k1 + L[2, 1] * k2
                B[row + 5, c] = L[0, 2] * k0 + L[1, 2] * k1 + L[2, 2] * k2
    M = B.T @ B
    return M, h


@kernel
def mass_and_rhs(q, dq, tau_motor, D):
    """Full M (n, n) and rhs = Q - h (n,) so that M ddq = rhs."""
    nj = D.nj
    n = D.n
    Mz, hz = mechanical_mass_and_bias(q, dq, D)
    M = np.zeros((n, n))
    rhs = np.zeros(n)
    for i in range(nj):
        M[i, i] = D.rotor[i]
    # element loops, not slice assignments and array expressions: each of those numba compiles as
    # its own broadcast kernel (cold compile), with the same arithmetic
    for i in range(n - nj):
        for k in range(n - nj):
            M[nj + i, nj + k] = Mz[i, k]
    for j in range(nj):
        tau_g = gear_torque(D.c[j], D.d[j], q[j], q[nj + j], dq[j], dq[nj + j])
        rhs[j] = tau_motor[j] - tau_g
        rhs[nj + j] = tau_g - hz[j]
    qe = np.ascontiguousarray(q[2 * nj:])
    dqe = np.ascontiguousarray(dq[2 * nj:])
    Kq = D.K_el @ qe
    Dv = D.D_el @ dqe
    for i in range(n - 2 * nj):
        rhs[2 * nj + i] = -Kq[i] - Dv[i] - hz[nj + i]
    return M, rhs


# The single-state functions below are Python over the kernels above (issue 17): each njit entry
# point over mass_and_rhs re-optimises its whole linked call tree, ~2-6 s of cold compile apiece.
def accelerations(q, dq, tau_motor, D):
    """Forward dynamics ddq (n,) of M(q) ddq = rhs (mass_and_rhs), solved by LAPACK."""
    M, rhs = mass_and_rhs(q, dq, tau_motor, D)
    return np.linalg.solve(M, rhs)


def energy(q, dq, D):
    """Kinetic and potential energy (gravity + strain + gear springs) at (q, dq), in J:
    T = 1/2 dq^T M dq, V = -sum_b m_b g . r_b + 1/2 q_e^T K_el q_e + 1/2 sum_j c_j (q_M - q_A)_j^2."""
    nj = D.nj
    M, _ = mass_and_rhs(q, np.zeros(q.size), np.zeros(nj), D)
    T = 0.5 * float(dq @ M @ dq)
    c = chain(q, dq, D)
    qe = q[2 * nj:]
    dqm = q[:nj] - q[nj:2 * nj]
    V = -float(c.m @ (c.r @ D.g)) + 0.5 * float(qe @ D.K_el @ qe) + 0.5 * float(np.sum(D.c * dqm * dqm))
    return T, V
