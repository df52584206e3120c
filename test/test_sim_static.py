"""The default robot at rest under gravity settles on the static solution: starting undeformed,
the PD-held arm (horizontal, stretched out) sags onto the closed-form superposition of gear
compliance and cantilever bending of both links (tip force, tip moment, self-weight)."""

import numpy as np
import pytest
from helpers import default_spec

from flexrobot_sim.robot import parse_robot
from flexrobot_sim.simulate import simulate


def closed_form_sag(robot):
    g = -robot.gravity_m_s2[2]
    j2, j3 = robot.joints[1], robot.joints[2]
    l1, l2 = robot.links
    pl = robot.payload
    for body in (j2.housing, j3.housing, pl):
        assert np.allclose(body.cog_m[1:], 0.0)        # the closed form below assumes COGs on the axis
    L1, L2 = l1.length_m, l2.length_m
    EI1 = l1.material.E_pa * l1.section.I_y_m4
    EI2 = l2.material.E_pa * l2.section.I_y_m4
    q1 = l1.mass_kg / L1 * g
    q2 = l2.mass_kg / L2 * g
    cp, c3, c2 = pl.cog_m[0], j3.housing.cog_m[0], j2.housing.cog_m[0]
    ex = robot.ee_offset_m[0]
    m3, mp, mL2, mL1 = j3.housing.mass_kg, pl.mass_kg, l2.mass_kg, l1.mass_kg

    def cantilever(P, M, q, L, EI):   # tip deflection and slope (downward loads)
        w = -(P * L**3 / (3 * EI) + M * L**2 / (2 * EI) + q * L**4 / (8 * EI))
        s = -(P * L**2 / (2 * EI) + M * L / EI + q * L**3 / (6 * EI))
        return w, s

    w2, s2 = cantilever(mp * g, mp * g * cp, q2, L2, EI2)
    M_el = g * (m3 * c3 + mL2 * L2 / 2 + mp * (L2 + cp))
    w1, s1 = cantilever(g * (m3 + mL2 + mp), M_el, q1, L1, EI1)
    M_sh = g * (j2.housing.mass_kg * c2 + mL1 * L1 / 2 + (m3 + mL2 + mp) * L1) + M_el
    d_e = L2 + ex
    return (-M_sh / j2.gearbox.stiffness_nm_rad * (L1 + d_e) + w1 + s1 * d_e
            - M_el / j3.gearbox.stiffness_nm_rad * d_e + w2 + s2 * ex)


def test_default_robot_settles_on_the_static_solution():
    spec = default_spec()
    spec["trajectory"]["waypoints"] = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    spec["trajectory"]["dwell"] = 1.5
    spec["simulation"]["static_start"] = False
    robot = parse_robot(spec)
    res = simulate(robot, rate_hz=500.0)
    sag = closed_form_sag(robot)
    z0 = res.ee_desired_m[-1, 2]
    assert res.ee_actual_m[0, 2] - z0 == pytest.approx(0.0, abs=1e-12)    # starts undeformed
    assert sag < -1e-3                                                     # a visible sag
    assert res.ee_actual_m[-1, 2] - z0 == pytest.approx(sag, rel=5e-3)
    assert abs(res.ee_actual_m[-1, 0] - res.ee_desired_m[-1, 0]) < 0.05 * abs(sag)
    # at rest: the motion has died out
    assert np.abs(res.dq_A_rad_s[-50:]).max() < 1e-4
    assert np.ptp(res.ee_actual_m[-50:, 2]) < 1e-3 * abs(sag)
