"""A beam driven kinematically about a vertical axis through its root (the classic spin-up problem,
Kane, Ryan & Banerjee, J. Guid. Control Dyn. 10, 1987): with geometric stiffening the in-plane
deflection stays bounded above the first bending frequency and the axial elongation recovered
from N(xi) is rho A Omega^2 L^3 / (3 E A); the linear model without it diverges there."""

import math

import numpy as np
import pytest
from helpers import S355, single_link_spec, tube

from flexrobot_sim.dynamics.integrate import IntegrationError
from flexrobot_sim.dynamics.stress import axial_extension
from flexrobot_sim.robot import parse_robot
from flexrobot_sim.simulate import Simulator

A_EDGE, T_WALL, L = 0.02, 0.001, 1.0


def first_bending_rad_s():
    A, I = tube(A_EDGE, T_WALL)
    return 1.8751041**2 / L**2 * math.sqrt(S355["E"] * I / (S355["rho"] * A))


def spin(omega, stiffening, samples=1200):
    """Spin up within 0.4 s (jerk-limited) to omega, then turn at constant speed."""
    t_up = 0.4
    a_max = 2 * omega / t_up
    spec = single_link_spec(n_v=4, n_w=2, n_t=2, L=L, a=A_EDGE, t=T_WALL, axis=(0, 0, 1),
                            stiffening=stiffening, waypoints=((0.0,), (omega * (t_up + 1.0),)),
                            v_max=omega, a_max=a_max, j_max=a_max / (0.25 * t_up), dwell=0.1, damping=0.005)
    sim = Simulator(parse_robot(spec))
    t, Q, V, ACC = sim.advance(samples)[:4]
    return sim, t, Q, V, ACC


def test_with_stiffening_the_spinning_beam_stays_bounded_and_stretches_as_predicted():
    omega = 1.5 * first_bending_rad_s()
    sim, t, Q, V, ACC = spin(omega, True)
    cruise = t > 0.7
    assert np.allclose(V[cruise, 1], omega, rtol=1e-9)               # driven at constant speed
    v_tip = Q[:, 2:6].sum(axis=1)                                    # poly shapes: tip value 1
    assert np.abs(v_tip).max() < 0.1 * L
    assert np.abs(v_tip[cruise]).max() < 0.01 * L
    u = [axial_extension(sim.model, Q[i], V[i], ACC[i], 0) for i in np.flatnonzero(cruise)[::25]]
    exact = S355["rho"] * omega**2 * L**3 / (3 * S355["E"])
    assert np.mean(u) == pytest.approx(exact, rel=5e-3)


def test_without_stiffening_the_linear_model_diverges_above_the_first_bending_frequency():
    w1 = first_bending_rad_s()
    with pytest.raises(IntegrationError, match=r"t = 0\.\d+ s.*link1\.v"):
        spin(1.5 * w1, False)
    # below it the linear model is still fine: the failure is the missing stiffening
    _, t, Q, _, _ = spin(0.5 * w1, False)
    assert np.abs(Q[:, 2:6].sum(axis=1)).max() < 0.1 * L
