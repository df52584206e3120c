"""A single clamped elastic link against the closed forms of Euler-Bernoulli bending and
Saint-Venant/Bredt torsion (the full robot model with one kinematically held joint)."""

import math

import numpy as np
import pytest
from helpers import BETA_L, S355, single_link_spec, tube

from flexrobot_sim.dynamics.modes import held_equilibrium, robot_modes
from flexrobot_sim.dynamics.stress import curvature_loads, root_loads_series
from flexrobot_sim.robot import parse_robot

L = 0.6


def bending_exact_hz():
    A, I = tube()
    return BETA_L**2 / L**2 * math.sqrt(S355["E"] * I / (S355["rho"] * A)) / (2 * math.pi)


def v_frequencies(n, kind="poly"):
    robot = parse_robot(single_link_spec(n_v=n, n_w=1, n_t=1, L=L, kind=kind))
    modes = robot_modes(robot)
    names = modes.coordinate_names
    return np.array([f for f, s in zip(modes.frequencies_hz, modes.shapes, strict=True)
                     if names[int(np.abs(s).argmax())].startswith("link1.v")])


def test_bending_frequencies_converge_from_above_to_beta_n_L():
    exact = bending_exact_hz()
    prev = None
    for n in range(3, 9):
        f = v_frequencies(n)[:3]
        k = min(3, f.size)
        assert np.all(f[:k] >= exact[:k] * (1 - 1e-5)), (n, f, exact)     # Rayleigh-Ritz upper bounds
        if prev is not None:
            assert np.all(f[:prev.size] <= prev * (1 + 1e-9)), (n, f, prev)  # more functions: lower
        prev = f
    assert np.abs(prev / exact - 1).max() < 0.005
    # the first three with too few polynomials are not within 0.5 %: the assertion above can fail
    assert abs(v_frequencies(4)[2] / exact[2] - 1) > 0.005


def test_beam_eigenfunctions_give_the_modes_directly():
    f = v_frequencies(3, kind="eigen")[:3]
    assert np.abs(f / bending_exact_hz() - 1).max() < 0.005


def test_torsion_frequency():
    robot = parse_robot(single_link_spec(n_v=1, n_w=1, n_t=4, L=L))
    sec = robot.links[0].section
    exact = math.pi / 2 * math.sqrt(S355["G"] * sec.I_t_m4 / (S355["rho"] * (sec.I_y_m4 + sec.I_z_m4))) / L
    modes = robot_modes(robot)
    ft = [f for f, s in zip(modes.frequencies_hz, modes.shapes, strict=True)
          if modes.coordinate_names[int(np.abs(s).argmax())].startswith("link1.theta")]
    assert ft[0] == pytest.approx(exact / (2 * math.pi), rel=0.005)


def _static(spec):
    robot = parse_robot(spec)
    model, q, _, _, _ = held_equilibrium(robot, [0.0])
    zero = np.zeros((1, q.size))
    loads = root_loads_series(q[None, :].copy(), zero, zero.copy(), model.data)[0][0, 0]
    return robot, model, q, loads


def test_static_tip_deflection_and_root_moment_under_a_tip_load_and_self_weight():
    P_mass, g = 3.0, 9.81
    robot, model, q, loads = _static(single_link_spec(gravity=(0, 0, -g), payload=P_mass, L=L))
    A, I = tube()
    EI = S355["E"] * I
    P = P_mass * g
    qd = S355["rho"] * A * g
    tip = model.end_effector(q)
    w_exact = -(P * L**3 / (3 * EI) + qd * L**4 / (8 * EI))
    assert tip[2] == pytest.approx(w_exact, rel=1e-3)
    assert tip[1] == pytest.approx(0.0, abs=1e-12)
    M_exact = P * L + qd * L**2 / 2
    N, Qy, Qz, Mx, My, Mz = loads
    assert My == pytest.approx(M_exact, rel=1e-6)
    assert Qz == pytest.approx(-(P + qd * L), rel=1e-6)
    assert abs(Mx) < 1e-9 * M_exact and abs(Mz) < 1e-9 * M_exact and abs(Qy) < 1e-9 * M_exact
    # the curvature form agrees (the quartic deflection is in the cubic-quartic polynomial span)
    assert curvature_loads(model, q)[0, 0, 4] == pytest.approx(M_exact, rel=1e-3)
    # and the deflection is the superposition: the test is not insensitive to the tip load
    assert abs(w_exact) > 1.5 * qd * L**4 / (8 * EI)


def test_bredt_shear_under_a_tip_torque():
    P_mass, g, e = 2.0, 9.81, -0.1     # payload off the axis: tip torque P e about the link axis
    robot, model, q, loads = _static(single_link_spec(gravity=(0, 0, -g), payload=P_mass, pcog=(0, e, 0)))
    sec = robot.links[0].section
    T = -P_mass * g * e                # Mx on the positive face: (r x f)_x with r_y = e, f_z = -P
    N, Qy, Qz, Mx, My, Mz = loads
    assert Mx == pytest.approx(T, rel=1e-5)     # deformed geometry: second-order change only
    GIt = S355["G"] * sec.I_t_m4
    theta_tip = sum(q[2 + i] for i, nm in enumerate(model.elastic_names) if "theta" in nm)
    assert theta_tip == pytest.approx(T * L / GIt, rel=1e-3)
    _, tau = sec.stresses(0.0, 0.0, 0.0, Mx, 0.0, 0.0)
    assert np.allclose(tau, T / (2 * sec.A_m_m2 * sec.t_m), rtol=1e-5)
    # the section points of the simulation see the torsion plus the transverse shear of Qz
    _, tau_all = sec.stresses(N, Qy, Qz, Mx, My, Mz)
    _, tau_q = sec.stresses(0.0, 0.0, Qz, 0.0, 0.0, 0.0)
    assert np.allclose(tau_all - tau_q, T / (2 * sec.A_m_m2 * sec.t_m), rtol=1e-5)
