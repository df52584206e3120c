"""Typed stepper interfaces (issue 15): named inputs built by keyword only, a named result that
simulate reads by field, the PD law and the gear torque in one place each."""

import inspect

import numpy as np
import pytest

from flexrobot_sim import example_robots, kernels, simulate
from flexrobot_sim.dynamics import control, gearbox, integrate, subsystem_dynamics
from flexrobot_sim.dynamics.solver_interface import (
    ControllerGains,
    GenAlphaSettings,
    Reference,
    RunResult,
    StepState,
    Tangent,
)


@pytest.mark.parametrize("cls, args", [
    (ControllerGains, (np.ones(2), 2 * np.ones(2), 3 * np.ones(2))),
    (GenAlphaSettings, (1e-3, 1, -0.1, 0.4, 0.3, 0.6, 1e-10, 8)),
    (Reference, tuple(np.zeros((3, 2)) for _ in range(4)) + (np.zeros(2, bool),)),
    (Tangent, (np.eye(2), np.eye(2))),
    (StepState, tuple(np.zeros(2) for _ in range(4))),
])
def test_inputs_cannot_be_built_by_position(cls, args):
    with pytest.raises(TypeError):
        cls(*args)
    made = cls(**dict(zip(cls._fields, args, strict=True)))
    assert made._fields == cls._fields


def test_swapped_gains_and_coefficients_land_in_the_named_fields():
    g = ControllerGains(kd=np.array([7.0]), kp=np.array([5.0]), tau_max=np.array([9.0]))
    assert g.kp[0] == 5.0 and g.kd[0] == 7.0
    s = GenAlphaSettings(alpha_f=0.4, alpha_m=-0.1, h_s=1e-3, out_every=2, beta=0.3, gamma=0.6,
                         newton_tol=1e-9, max_newton=5)
    assert (s.alpha_m, s.alpha_f) == (-0.1, 0.4)
    assert isinstance(s.out_every, int) and isinstance(s.max_newton, int) and isinstance(s.h_s, float)


def test_inputs_with_mismatched_shapes_raise():
    with pytest.raises(ValueError):
        ControllerGains(kp=np.ones(2), kd=np.ones(3), tau_max=np.ones(2))
    with pytest.raises(ValueError):
        Reference(q_d=np.zeros((3, 2)), dq_d=np.zeros((3, 2)), ddq_d=np.zeros((3, 2)), tau_ff=np.zeros((3, 2)),
                  prescribed=np.zeros(3, bool))


def test_steppers_take_six_named_structures():
    for run in (integrate.genalpha_run, subsystem_dynamics.genalpha_run):
        assert list(inspect.signature(run.py_func).parameters) == ["D", "x0", "ref", "gains", "tangent", "settings"]


@pytest.fixture(scope="module")
def sim():
    robot = kernels._chain(1, dynamics="direct")
    return simulate.Simulator(robot, rate_hz=200.0, cycles=1)


def _run(sim, run, gains, settings):
    q, v, a, acc = sim.initial_state()
    t = (np.arange(4) + 1) * sim.h
    QD, DQD, DDQD = sim.desired(t)
    FF = control.feedforward(sim.model, sim.gains, QD)
    ref = Reference(q_d=QD, dq_d=DQD, ddq_d=DDQD, tau_ff=FF, prescribed=sim.presc)
    return run(sim.model.data, StepState(q=q, v=v, a=a, acc=acc), ref, gains, sim.tangent, settings)


@pytest.mark.parametrize("run", [integrate.genalpha_run, subsystem_dynamics.genalpha_run], ids=["direct", "recursive"])
def test_the_named_result_has_the_fields_simulate_reads(sim, run):
    out = _run(sim, run, sim.gains.controller(), sim.settings._replace(out_every=2))
    assert isinstance(out, RunResult)
    assert out.status == integrate.OK and out.k_fail == 4 and out.worst == 0
    n, nj = sim.model.data.n, sim.model.data.nj
    assert out.Q.shape == out.V.shape == out.ACC.shape == (2, n) and out.TAU.shape == (2, nj)
    np.testing.assert_array_equal(out.final_state().acc, out.acc)
    np.testing.assert_array_equal(out.Q[-1], out.q)
    src = inspect.getsource(simulate.Simulator.advance)
    for field in RunResult._fields:
        assert f"out.{field}" in src, f"simulate does not read RunResult.{field} by name"


def test_a_structure_in_the_wrong_slot_raises(sim):
    """Two structures swapped (gains where the settings go) fail numba's typing instead of running."""
    from numba.core.errors import TypingError

    with pytest.raises(TypingError):
        _run(sim, integrate.genalpha_run, sim.settings, sim.gains.controller())


def test_the_motor_torque_is_the_pd_law_of_control(sim):
    """The stepper's stored torque is control.pd_torque of its own stored state, and kp, kd
    enter as named: kd multiplies the velocity error (a swap changes the torque)."""
    g = sim.gains.controller()
    out = _run(sim, integrate.genalpha_run, g, sim.settings._replace(out_every=1))
    t = (np.arange(4) + 1) * sim.h
    QD, DQD, _ = sim.desired(t)
    FF = control.feedforward(sim.model, sim.gains, QD)
    nj = sim.model.data.nj
    tau = np.array([control.pd_torque(out.Q[k, :nj], out.V[k, :nj], QD[k], DQD[k], FF[k], g.kp, g.kd, g.tau_max)
                    for k in range(4)])
    # TAU is the torque of the last Newton iterate; the stored state is the accepted stage after it
    np.testing.assert_allclose(out.TAU, tau, rtol=1e-6, atol=1e-6)
    swapped = np.array([control.pd_torque(out.Q[k, :nj], out.V[k, :nj], QD[k], DQD[k], FF[k], g.kd, g.kp,
                                          g.tau_max) for k in range(4)])
    assert np.abs(swapped - out.TAU).max() > 1e3 * np.abs(tau - out.TAU).max()
    q_M, dq_M = np.array([0.1]), np.array([2.0])
    one = control.pd_torque(q_M, dq_M, np.zeros(1), np.zeros(1), np.zeros(1), np.array([10.0]), np.array([1.0]),
                            np.array([1e3]))
    assert one[0] == -10.0 * 0.1 - 1.0 * 2.0


def test_gear_torque_is_the_one_of_gearbox():
    c, d = np.array([3e4, 2e4]), np.array([10.0, 5.0])
    q_M, q_A, dq_M, dq_A = (np.array(x) for x in ([0.01, -0.02], [0.0, 0.01], [0.5, 0.0], [0.0, 0.2]))
    np.testing.assert_array_equal(gearbox.gear_torque(c, d, q_M, q_A, dq_M, dq_A),
                                  c * (q_M - q_A) + d * (dq_M - dq_A))
    assert gearbox.gear_torque(c[0], d[0], q_M[0], q_A[0], dq_M[0], dq_A[0]) == c[0] * 0.01 + d[0] * 0.5
    r = simulate.simulate(example_robots.elastic_chain(1, dwell_s=0.0, move_rad=0.01), cycles=1, rate_hz=200.0)
    D_c = np.array([3.0e4])
    np.testing.assert_allclose(r.tau_gear_nm, D_c * (r.q_M_rad - r.q_A_rad) + 10.0 * (r.dq_M_rad_s - r.dq_A_rad_s),
                               rtol=1e-12, atol=1e-9)
