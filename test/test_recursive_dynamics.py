"""The O(n) subsystem recursion (flexrobot_sim.dynamics.subsystem_dynamics) against the direct form
M(q) ddq = rhs (flexrobot_sim.dynamics.model): forward dynamics, the integrator's shifted solve, the
generalized-alpha stepper and a 10-link elastic chain over a 5 s load case with stresses."""

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import flexrobot_sim.simulate as simulate_mod
from flexrobot_common.errors import UserError
from flexrobot_sim import example_robots
from flexrobot_sim.dynamics import subsystem_dynamics as sd
from flexrobot_sim.dynamics.model import build_model, mass_and_rhs
from flexrobot_sim.robot import SimSettings, parse_robot

EPS = np.finfo(float).eps
G = 9.81

# ----------------------------------------------------------------------------- random chains
finite = dict(allow_nan=False, allow_infinity=False)


def _vec(lo, hi):
    return st.lists(st.floats(lo, hi, **finite), min_size=3, max_size=3)


_axis = _vec(-1.0, 1.0).filter(lambda v: np.linalg.norm(v) > 0.1)


@st.composite
def chains(draw, n):
    """Robot descriptions of serial chains of n elastic subsystems (and maybe a rigid base joint)
    with random geometry, axes, gears, housings, payload, shape functions (several per direction),
    gravity direction, structural damping, with and without geometric stiffening."""
    spec = example_robots.elastic_chain_spec(n, rigid_base=draw(st.booleans()))
    for j in spec["joints"]:
        j["axis"] = draw(_axis)
        j["rpy"] = draw(_vec(-3.1, 3.1))
        j["offset"] = draw(_vec(-0.05, 0.05))
        j["gearbox"]["stiffness"] = draw(st.floats(5e3, 5e4))
        j["gearbox"]["damping"] = draw(st.floats(1.0, 30.0))
        j["housing"] = dict(mass=draw(st.floats(0.1, 3.0)), cog=draw(_vec(-0.05, 0.05)),
                            inertia=draw(_vec(1e-4, 1e-2)))
    kind = draw(st.sampled_from(["poly", "eigen"]))
    for lk in spec["links"]:
        lk["length"] = draw(st.floats(0.15, 0.8))
        lk["offset"] = draw(_vec(-0.05, 0.05))
        lk["section"] = dict(profile="hollow_square", a=draw(st.floats(0.025, 0.05)), t=draw(st.floats(0.002, 0.005)))
        lk["shape_functions"] = dict(kind=kind, v=draw(st.integers(1, 3)), w=draw(st.integers(1, 3)),
                                     theta=draw(st.integers(1, 2)))
    spec["payload"] = dict(mass=draw(st.floats(0.0, 3.0)), cog=draw(_vec(-0.05, 0.05)), inertia=draw(_vec(1e-4, 5e-3)))
    g = np.array(draw(_axis))
    spec["gravity"] = (G * g / np.linalg.norm(g)).tolist()
    spec["simulation"].update(structural_damping=draw(st.floats(0.005, 0.05)),
                              geometric_stiffening=draw(st.booleans()), rotary_inertia=draw(st.booleans()))
    return spec


def _state(model, seed):
    """Random state: joint angles over the full circle, Ritz coordinates up to 1 % of the link
    length (bending, tip values) and 0.02 rad (torsion), fast motion, large motor torques."""
    rng = np.random.default_rng(seed)
    D = model.data
    nj = D.nj
    q = np.zeros(D.n)
    dq = np.zeros(D.n)
    q[:2 * nj] = rng.uniform(-np.pi, np.pi, 2 * nj)
    dq[:2 * nj] = rng.uniform(-3.0, 3.0, 2 * nj)
    for lk, t in enumerate(model.links):
        e = slice(2 * nj + D.l_e0[lk], 2 * nj + D.l_e0[lk] + t.ne)
        scale = np.r_[np.full(t.n_v + t.n_w, 0.01 * t.L_m), np.full(t.n_t, 0.02)]
        q[e] = rng.uniform(-1.0, 1.0, t.ne) * scale
        dq[e] = rng.uniform(-30.0, 30.0, t.ne) * scale
    return q, dq, rng.uniform(-50.0, 50.0, nj)


def _scaled_condition(M):
    s = 1.0 / np.sqrt(np.diag(M))
    return float(np.linalg.cond(M * s[:, None] * s[None, :]))


def _check_solution(M, b, y, *, free=None):
    """y solves M y = b to round-off: backward error (relative residual) at machine precision, and
    the forward difference to the dense LU solution within 1e-10 relative, or within the round-off
    bound eps * kappa of the (diagonally scaled) condition number where that is larger: no
    backward-stable method can do better than that, the direct form included."""
    idx = np.arange(M.shape[0]) if free is None else free
    Mf = M[np.ix_(idx, idx)]
    assert np.all(np.isfinite(y))
    res = np.abs(Mf @ y[idx] - b[idx]).max() / (np.abs(Mf).max() * np.abs(y[idx]).max() + np.abs(b[idx]).max())
    assert res <= 1e-13, res
    y_lu = np.linalg.solve(Mf, b[idx])
    rel = np.abs(y[idx] - y_lu).max() / np.abs(y_lu).max()
    assert rel <= 1e-10 + EPS * _scaled_condition(Mf), (rel, _scaled_condition(Mf))
    return rel


@pytest.mark.parametrize("n_links", [1, 2, 3, 5, 7, 10])
@given(data=st.data(), seed=st.integers(0, 2**32 - 1))
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_recursion_agrees_with_direct_form(n_links, data, seed):
    spec = data.draw(chains(n_links))
    model = build_model(parse_robot(spec))
    D = model.data
    q, dq, tau = _state(model, seed)
    ddq = sd.accelerations(q, dq, tau, D)
    M, rhs = mass_and_rhs(q, dq, tau, D)
    _check_solution(M, rhs, ddq)
    ddq_direct = model.accelerations(q, dq, tau)
    rel = np.abs(ddq - ddq_direct).max() / np.abs(ddq_direct).max()
    assert rel <= 1e-10 + EPS * _scaled_condition(M), rel


@pytest.mark.parametrize("n_links", [1, 4, 8])
@given(data=st.data(), seed=st.integers(0, 2**32 - 1))
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_shifted_solve_with_prescribed_joints(n_links, data, seed):
    """(M + S) y = Q - h with the integrator's subsystem-local S (gear coupling, PD gains, K_el, D_el)
    and prescribed joints (their accelerations given, their rows dropped) equals the dense solve."""
    spec = data.draw(chains(n_links))
    model = build_model(parse_robot(spec))
    D = model.data
    nj = D.nj
    q, dq, tau = _state(model, seed)
    rng = np.random.default_rng(seed + 1)
    gp, bp = 10.0 ** rng.uniform(-4, -2), 10.0 ** rng.uniform(-8, -5)
    kp, kd = rng.uniform(0, 5e3, nj), rng.uniform(0, 2e2, nj)
    presc = np.array(data.draw(st.lists(st.booleans(), min_size=nj, max_size=nj)))
    sMM = gp * (D.d + kd) + bp * (D.c + kp)
    sMA = -(gp * D.d + bp * D.c)
    sAA = gp * D.d + bp * D.c
    S = np.zeros((D.n, D.n))
    for j in range(nj):
        S[j, j], S[nj + j, nj + j] = sMM[j], sAA[j]
        S[j, nj + j] = S[nj + j, j] = sMA[j]
    S[2 * nj:, 2 * nj:] = gp * D.D_el + bp * D.K_el
    Q = rng.normal(size=D.n) * 100.0
    y_p = rng.normal(size=D.n) * 10.0
    y = sd.subsystem_solve(q, dq, D, Q, D.rotor + sMM, sMA, sAA, gp, bp, presc, y_p)
    M, rhs = mass_and_rhs(q, dq, tau, D)
    h = sd.generalized_forces(q, dq, tau, D) - rhs
    fixed = np.zeros(D.n, bool)
    fixed[:nj] = fixed[nj:2 * nj] = presc
    free = np.flatnonzero(~fixed)
    assert np.array_equal(y[fixed], y_p[fixed])
    b = Q - h - (M + S)[:, fixed] @ y_p[fixed]
    _check_solution(M + S, b, y, free=free)


# ----------------------------------------------------------------------------- the simulator path
def _simulate(robot, dynamics, monkeypatch, *, stream_s=None, cycles=1):
    """simulate.py's machinery with the chosen forward dynamics: through the config switch
    simulation.dynamics once it is wired in, until then by handing the Simulator the stepper."""
    if "dynamics" in {f.name for f in dataclasses.fields(SimSettings)}:
        spec = dict(robot.spec)
        spec["simulation"] = dict(spec.get("simulation") or {}, dynamics=dynamics)
        robot = parse_robot(spec)
    else:
        fd = sd.select_forward_dynamics(build_model(robot), dynamics)
        monkeypatch.setattr(simulate_mod, "genalpha_run", fd.genalpha_run, raising=True)
    if stream_s is not None:
        return next(simulate_mod.stream(robot, chunk_s=stream_s, cycles=cycles))
    return simulate_mod.simulate(robot, cycles=cycles)


def _agree(a, b, n_joint_cols, newton_tol):
    """States of two runs agree, joint angles and Ritz coordinates separately: to 1e-9 relative
    plus what the Newton tolerance allows (each step's positions are converged to newton_tol)."""
    allowed = a.shape[0] * newton_tol
    for part in (slice(0, n_joint_cols), slice(n_joint_cols, None)):
        scale = np.abs(a[:, part]).max()
        assert np.abs(a[:, part] - b[:, part]).max() <= 1e-9 * scale + allowed


def test_stepper_matches_direct_stepper_with_a_prescribed_joint(monkeypatch):
    spec = example_robots.elastic_chain_spec(3, rigid_base=True)
    spec["joints"][2]["prescribed"] = True
    spec["simulation"]["newton_tol"] = 1e-15       # converged to round-off: compare the dynamics, not tol
    robot = parse_robot(spec)
    direct = _simulate(robot, "direct", monkeypatch, stream_s=0.3)
    rec = _simulate(robot, "recursive", monkeypatch, stream_s=0.3)
    nj = len(robot.joints)
    Qd = np.c_[direct.q_M_rad, direct.q_A_rad, direct.q_e]
    Qr = np.c_[rec.q_M_rad, rec.q_A_rad, rec.q_e]
    assert not np.array_equal(Qd, Qr)          # the recursion ran: its round-off differs
    _agree(Qd, Qr, 2 * nj, robot.sim.newton_tol)
    assert np.allclose(rec.q_A_rad[:, 2], rec.q_d_rad[:, 2], rtol=0, atol=1e-12)   # prescribed joint follows q_d
    assert np.abs(rec.q_e).max() > 1e-6        # and the links do deform


def test_ten_link_chain_five_seconds_with_stresses(monkeypatch):
    robot = example_robots.elastic_chain(10, dwell_s=0.6)
    res = _simulate(robot, "recursive", monkeypatch, cycles=2)
    assert res.t_task_s >= 5.0 and res.t_s[-1] >= 5.0
    assert res.q_e.shape[1] == 80 and len(res.stress_point_names) == res.sigma_pa.shape[1] >= 10 * 4
    for arr in (res.q_e, res.sigma_pa, res.tau_pa, res.section_loads, res.ee_error_m):
        assert np.all(np.isfinite(arr))
    assert np.abs(res.sigma_pa).max() > 1e6 and np.abs(res.tau_pa).max() > 1e4
    assert res.J_osc_m < 0.5
    # the first 0.25 s coincide with the direct form's
    with monkeypatch.context() as mp:
        direct = _simulate(robot, "direct", mp, stream_s=0.25, cycles=2)
    k = direct.t_s.size
    _agree(np.c_[direct.q_A_rad, direct.q_e], np.c_[res.q_A_rad[:k], res.q_e[:k]], len(robot.joints),
           robot.sim.newton_tol)
    # at rest after the last dwell the last link's root carries the weight of the link and payload
    link = robot.links[-1]
    weight = (link.mass_kg + robot.payload.mass_kg) * G
    F = res.section_loads[-1, -6:-3]
    assert abs(np.linalg.norm(F) - weight) <= 0.01 * weight


def test_select_forward_dynamics():
    one = build_model(example_robots.elastic_chain(1))
    many = build_model(example_robots.elastic_chain(max(sd.CROSSOVER_LINKS, 2)))
    assert sd.select_forward_dynamics(many).name == "recursive"
    assert sd.select_forward_dynamics(one, "direct").name == "direct"
    assert sd.select_forward_dynamics(one, "recursive").genalpha_run is sd.genalpha_run
    expected = "recursive" if len(one.links) >= sd.CROSSOVER_LINKS else "direct"
    assert sd.select_forward_dynamics(one, "auto").name == expected
    with pytest.raises(UserError, match="simulation.dynamics"):
        sd.select_forward_dynamics(one, "fast")
