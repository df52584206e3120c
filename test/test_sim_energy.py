"""The model is conservative: the projection equation equals Lagrange's equations of its kinetic
energy, and a free swing (no damping, control or gravity) keeps T + V constant."""

import numpy as np
import pytest
from helpers import default_spec
from scipy.integrate import solve_ivp

from flexrobot_sim.dynamics.integrate import first_order_rhs
from flexrobot_sim.dynamics.model import build_model, energy, mechanical_mass_and_bias
from flexrobot_sim.robot import parse_robot


def free_robot(shapes=(3, 2, 1), gravity=(0.0, 0.0, 0.0)):
    spec = default_spec()
    spec["gravity"] = list(gravity)
    for j in spec["joints"]:
        j["gearbox"]["damping"] = 0.0
        j["control"] = {"kp": 0.0, "kd": 0.0}
    spec["control"]["gravity_compensation"] = False
    spec["simulation"]["structural_damping"] = 0.0
    spec["simulation"]["shape_functions"] = {"kind": "poly", "v": shapes[0], "w": shapes[1], "theta": shapes[2]}
    return parse_robot(spec)


def random_state(n, nj, seed):
    rng = np.random.default_rng(seed)
    q = np.zeros(n)
    q[nj:2 * nj] = rng.uniform(-1.2, 1.2, nj)
    q[:nj] = q[nj:2 * nj] + rng.normal(0, 0.01, nj)
    q[2 * nj:] = rng.normal(0, 2e-3, n - 2 * nj)
    dq = np.zeros(n)
    dq[nj:2 * nj] = rng.normal(0, 1.5, nj)
    dq[:nj] = dq[nj:2 * nj] + rng.normal(0, 0.1, nj)
    dq[2 * nj:] = rng.normal(0, 0.1, n - 2 * nj)
    return q, dq


@pytest.mark.parametrize("seed", [1, 2])
def test_bias_forces_are_lagranges_equations_of_the_kinetic_energy(seed):
    """h(q, dq) = dM/dt dq - 1/2 d(dq^T M dq)/dq + dV_g/dq, by central differences of M and V_g."""
    robot = free_robot(shapes=(3, 3, 2), gravity=(0.0, 0.0, -9.81))
    D = build_model(robot).data
    n, nj = D.n, D.nj
    q, dq = random_state(n, nj, seed)
    _, h = mechanical_mass_and_bias(q, dq, D)
    dz = dq[nj:]
    zero = np.zeros(n)

    def Vg(x):
        T, V = energy(x, zero, D)
        qe = x[2 * nj:]
        return V - 0.5 * qe @ D.K_el @ qe - 0.5 * np.sum(D.c * (x[:nj] - x[nj:2 * nj]) ** 2)

    eps = 1e-6
    Mdot = np.zeros((D.nz, D.nz))
    grad_T = np.zeros(D.nz)
    grad_V = np.zeros(D.nz)
    for i in range(D.nz):
        e = np.zeros(n)
        e[nj + i] = eps
        dM = (mechanical_mass_and_bias(q + e, zero, D)[0] - mechanical_mass_and_bias(q - e, zero, D)[0]) / (2 * eps)
        Mdot += dM * dz[i]
        grad_T[i] = 0.5 * dz @ dM @ dz
        grad_V[i] = (Vg(q + e) - Vg(q - e)) / (2 * eps)
    expected = Mdot @ dz - grad_T + grad_V
    assert np.abs(h - expected).max() < 1e-6 * np.abs(expected).max()
    assert np.abs(expected).max() > 1.0      # a real, non-trivial bias force


def test_free_swing_conserves_energy():
    robot = free_robot()
    model = build_model(robot)
    D = model.data
    n, nj = D.n, D.nj
    q, dq = random_state(n, nj, 3)
    zero = np.zeros(nj)
    no_limit = np.full(nj, 1e12)
    free = np.zeros(nj, bool)

    def f(t, y):
        return first_order_rhs(y, zero, zero, zero, zero, zero, zero, no_limit, free, D)

    E0 = sum(model.energy(q, dq))
    sol = solve_ivp(f, (0.0, 0.2), np.r_[q, dq], method="DOP853", rtol=1e-12, atol=1e-14,
                    t_eval=np.linspace(0.0, 0.2, 41))
    assert sol.success
    E = np.array([sum(model.energy(y[:n], y[n:])) for y in sol.y.T])
    assert np.abs(E - E0).max() / E0 < 1e-6
    # the swing really moves: joints turn and the elastic energy is exchanged
    assert np.abs(sol.y[nj:2 * nj, -1] - q[nj:2 * nj]).max() > 0.1
    strain = [0.5 * y[2 * nj:n] @ D.K_el @ y[2 * nj:n] for y in sol.y.T]
    assert max(strain) - min(strain) > 1e-3 * E0


def test_root_loads_walk_with_accelerations_matches_the_jacobians():
    """The walk with known accelerations (stress.root_loads_series) gives the section loads of
    stress.py's equilibrium of the outboard bodies, evaluated here with the accelerations
    a_b = J_T ddz + a_T, alpha_b = J_R ddz + a_R of chain()'s Jacobians and bias (the equations
    of motion's walk): F = sum m_b (g - a_b), M = sum (r_b - r_root) x m_b (g - a_b) - (I_b alpha_b
    + w_b x I_b w_b), both in the root frame."""
    from flexrobot_sim.dynamics.kinematics import chain
    from flexrobot_sim.dynamics.stress import root_loads_series

    robot = free_robot(shapes=(3, 3, 2), gravity=(0.0, 0.0, -9.81))
    D = build_model(robot).data
    q, dq = random_state(D.n, D.nj, 7)
    ddq = np.random.default_rng(8).normal(0, 5.0, D.n)
    c = chain(q, dq, D)
    ddz = ddq[D.nj:]
    a = np.einsum("bij,j->bi", c.JT, ddz) + c.aT
    al = np.einsum("bij,j->bi", c.JR, ddz) + c.aR
    f = c.m[:, None] * (D.g - a)
    dL = np.einsum("bij,bj->bi", c.I, al) + np.cross(c.w, np.einsum("bij,bj->bi", c.I, c.w))
    loads = root_loads_series(q[None, :], dq[None, :], ddq[None, :], D)[0][0]
    assert loads.shape == (D.l_L.size, 6)
    for lk in range(D.l_L.size):
        out = slice(int(c.first[lk]), None)
        F = f[out].sum(axis=0)
        M = (np.cross(c.r[out] - c.root_r[lk], f[out]) - dL[out]).sum(axis=0)
        expected = np.r_[c.root_A[lk].T @ F, c.root_A[lk].T @ M]
        assert np.abs(expected[3:]).max() > 1.0          # the loads are not trivially small
        assert np.allclose(loads[lk], expected, rtol=1e-11, atol=1e-9 * np.abs(expected).max())


def test_rigid_gravity_feedforward_is_the_models_static_torque():
    """control's gravity compensation (rigid chain, link masses at mid-length) equals the joint rows
    of the full model's bias at rest with q_e = 0 (Gauss slices)."""
    from flexrobot_sim.dynamics.rigid_robot import gravity_torques

    model = build_model(free_robot(gravity=(0.0, 0.0, -9.81)))
    D = model.data
    for pose in ([0.0, 0.0, 0.0], [0.4, 0.7, -1.3], [-1.0, -0.3, 2.0]):
        pose = np.array(pose)
        _, h = mechanical_mass_and_bias(model.rigid_state(pose), np.zeros(D.n), D)
        ref = h[:D.nj]                  # the projection equation's joint rows at rest, q_e = 0
        assert np.allclose(gravity_torques(pose, D), ref, rtol=1e-12, atol=1e-9)
        assert np.abs(ref).max() > 1.0
