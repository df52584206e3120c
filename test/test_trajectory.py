"""Jerk-limited pick-and-place trajectory: closed forms, limits, synchronisation, continuity, periodicity."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexrobot_common.errors import UserError
from flexrobot_sim.trajectory import (
    check_limits,
    double_s_time,
    plan_from_spec,
    plan_pick_and_place,
    segment_times,
)

WP3 = [[0.0, 0.0, 0.0], [1.2, 0.6, -0.4], [0.3, -0.5, 0.9]]
V3, A3, J3 = [2.0, 1.5, 3.0], [6.0, 4.0, 10.0], [40.0, 30.0, 90.0]


def dense(traj, n=40001):
    t = np.linspace(0.0, traj.t_task_s, n)
    return t, *traj.sample(t)


# ----------------------------------------------------------------------------- single joint, closed forms
# (h, v, a, j, hand formula of the rest-to-rest time, peak velocity, peak acceleration)
CASES = {
    "v and a reached": (3.0, 1.0, 2.0, 10.0, lambda h, v, a, j: h / v + v / a + a / j,
                        lambda h, v, a, j: v, lambda h, v, a, j: a),
    "v reached, a not": (3.0, 1.0, 5.0, 10.0, lambda h, v, a, j: h / v + 2 * math.sqrt(v / j),
                         lambda h, v, a, j: v, lambda h, v, a, j: math.sqrt(v * j)),
    "a reached, v not": (1.0, 10.0, 2.0, 10.0, lambda h, v, a, j: a / j + math.sqrt(a * a / j**2 + 4 * h / a),
                         lambda h, v, a, j: a * (math.sqrt(a * a / j**2 + 4 * h / a) / 2 - a / (2 * j)),
                         lambda h, v, a, j: a),
    "neither reached": (0.1, 10.0, 20.0, 10.0, lambda h, v, a, j: 4 * (h / (2 * j)) ** (1 / 3),
                        lambda h, v, a, j: j * (h / (2 * j)) ** (2 / 3), lambda h, v, a, j: (h * j * j / 2) ** (1 / 3)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_single_joint_double_s_closed_forms(case):
    h, v, a, j, T_hand, v_pk, a_pk = CASES[case]
    T = T_hand(h, v, a, j)
    assert double_s_time(h, v, a, j) == pytest.approx(T, rel=1e-12)
    assert double_s_time(-h, v, a, j) == pytest.approx(T, rel=1e-12)
    np.testing.assert_allclose(segment_times([[0.0], [h]], v, a, j), [T, T], rtol=1e-12)
    tr = plan_pick_and_place([[0.0], [h]], v, a, j, dwell_s=0.5)
    assert tr.t_cycle_s == pytest.approx(2 * T + 1.0, rel=1e-12)
    t = np.linspace(0.0, T, 20001)
    q, dq, ddq = tr.sample(t)
    assert q[-1, 0] == pytest.approx(h, rel=1e-12)
    assert dq[-1, 0] == pytest.approx(0.0, abs=1e-12) and ddq[-1, 0] == pytest.approx(0.0, abs=1e-9)
    assert dq.max() == pytest.approx(v_pk(h, v, a, j), rel=1e-6)
    assert ddq.max() == pytest.approx(a_pk(h, v, a, j), rel=1e-3)  # sampled peak of a ramp
    assert -ddq.min() == pytest.approx(a_pk(h, v, a, j), rel=1e-3)
    # the move is symmetric: q(T/2) = h/2
    assert tr.sample(T / 2)[0][0] == pytest.approx(h / 2, rel=1e-12)


def test_v_reached_position_matches_integrated_profile():
    # independent check of the closed-form position: trapezoidal integration of the sampled velocity
    tr = plan_pick_and_place([[0.0], [3.0]], 1.0, 2.0, 10.0, dwell_s=0.0)
    t = np.linspace(0.0, tr.segment_times_s[0], 200001)
    q, dq, ddq = tr.sample(t)
    q_int = np.concatenate([[0.0], np.cumsum((dq[1:, 0] + dq[:-1, 0]) / 2 * np.diff(t))])
    np.testing.assert_allclose(q[:, 0], q_int, atol=1e-9)
    dq_int = np.concatenate([[0.0], np.cumsum((ddq[1:, 0] + ddq[:-1, 0]) / 2 * np.diff(t))])
    np.testing.assert_allclose(dq[:, 0], dq_int, atol=1e-8)


# ----------------------------------------------------------------------------- limits, optimality, sync
@settings(max_examples=15, deadline=None)
@given(st.integers(1, 3), st.integers(2, 4), st.integers(0, 2**32 - 1))
def test_limits_respected_and_jerk_active(nj, K, seed):
    rng = np.random.default_rng(seed)
    wp = rng.uniform(-2.0, 2.0, size=(K, nj))
    v, a, j = rng.uniform(0.5, 3, nj), rng.uniform(1, 10, nj), rng.uniform(5, 100, nj)
    tr = plan_pick_and_place(wp, v, a, j, dwell_s=rng.uniform(0, 0.5, K), cycles=2)
    t, q, dq, ddq = dense(tr, 60001)
    dt = t[1] - t[0]
    assert np.all(np.abs(dq) <= v * (1 + 1e-9))
    assert np.all(np.abs(ddq) <= a * (1 + 1e-9))
    assert np.all(np.abs(np.diff(ddq, axis=0)) / dt <= j * (1 + 1e-6))
    # time-optimal double-S: in every move some joint runs at its jerk limit; the exact peaks agree
    d = np.abs(tr.deltas_rad)
    np.testing.assert_allclose((d * tr.path_jerk[:, None] / j).max(axis=1), 1.0, rtol=1e-12)
    peaks = check_limits(tr, v, a, j)
    assert np.all(np.abs(dq).max(axis=0) <= peaks["velocity"] * (1 + 1e-9))
    # synchronised move cannot beat any joint's own minimal time
    own = double_s_time(tr.deltas_rad, v, a, j)
    assert np.all(tr.segment_times_s >= own.max(axis=1) * (1 - 1e-12))


def test_sync_time_equals_slowest_joint_when_it_binds_all_limits():
    # joint 0 moves farthest with the same limits: it binds V, A and J, so T = its own minimal time
    wp = [[0.0, 0.0, 0.0], [2.0, 1.0, -0.5]]
    T = segment_times(wp, 1.5, 4.0, 30.0)
    np.testing.assert_allclose(T, double_s_time(2.0, 1.5, 4.0, 30.0), rtol=1e-13)


def test_joints_start_and_stop_together():
    tr = plan_pick_and_place(WP3, V3, A3, J3, dwell_s=0.2)
    for k in range(3):
        t0, T = tr.segment_start_s[k], tr.segment_times_s[k]
        t = np.linspace(t0, t0 + T, 2001)
        _, dq, ddq = tr.sample(t)
        ratio = dq / tr.deltas_rad[k]  # the common path speed ds/dt of all joints
        np.testing.assert_allclose(ratio, ratio[:, :1].repeat(3, axis=1), rtol=1e-12, atol=1e-12)
        assert np.all(ratio[1:-1] > 0)  # every joint moves over the whole move
        np.testing.assert_allclose(dq[[0, -1]], 0.0, atol=1e-12)
        # dwell after the move: at rest on the waypoint
        q_d, dq_d, ddq_d = tr.sample(np.linspace(t0 + T, t0 + T + 0.2, 11)[:-1])
        np.testing.assert_allclose(q_d, np.broadcast_to(WP3[(k + 1) % 3], q_d.shape), atol=1e-12)
        np.testing.assert_allclose(dq_d[0], 0.0, atol=1e-15)  # arrival instant: round-off only
        np.testing.assert_array_equal(dq_d[1:], 0.0)
        np.testing.assert_array_equal(ddq_d[1:], 0.0)


def test_continuity_across_segments_and_cycles():
    tr = plan_pick_and_place(WP3, V3, A3, J3, dwell_s=[0.3, 0.0, 0.1], cycles=3)
    switch = np.concatenate([c * tr.t_cycle_s + np.concatenate([tr.segment_start_s,
                                                                tr.segment_start_s + tr.segment_times_s])
                             for c in range(3)] + [[tr.t_task_s]])
    eps = 1e-9
    lo, hi = tr.sample(switch - eps), tr.sample(switch + eps)
    for x0, x1, bound in zip(lo, hi, (V3, A3, J3), strict=True):
        # a jump over 2 eps is bounded by the next derivative's limit
        assert np.all(np.abs(x1 - x0) <= 2 * eps * np.array(bound) * (1 + 1e-3) + 1e-12)
    # the whole task is a continuous C2 path: no jump larger than a step's worth anywhere
    t, q, dq, ddq = dense(tr, 200001)
    dt = t[1] - t[0]
    assert np.all(np.abs(np.diff(q, axis=0)) <= np.array(V3) * dt * (1 + 1e-9))
    assert np.all(np.abs(np.diff(dq, axis=0)) <= np.array(A3) * dt * (1 + 1e-9))


def test_periodic_and_rest_at_start_and_end():
    tr = plan_pick_and_place(WP3, V3, A3, J3, dwell_s=0.25, cycles=3)
    assert tr.t_task_s == pytest.approx(3 * tr.t_cycle_s)
    assert tr.cycle_end_s == pytest.approx([tr.t_cycle_s, 2 * tr.t_cycle_s, 3 * tr.t_cycle_s])
    t = np.linspace(0.0, tr.t_cycle_s, 5001)[:-1]
    a, b = tr.sample(t), tr.sample(t + tr.t_cycle_s)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, atol=1e-9)
    for tt in (0.0, tr.t_cycle_s, tr.t_task_s, -1.0, tr.t_task_s + 1.0):
        q, dq, ddq = tr.sample(tt)
        np.testing.assert_allclose(q, WP3[0], atol=1e-12)
        np.testing.assert_allclose(dq, 0.0, atol=1e-12)
        np.testing.assert_allclose(ddq, 0.0, atol=1e-9)
    # the sample grid shape is kept
    q, _, _ = tr.sample(np.zeros((4, 5)))
    assert q.shape == (4, 5, 3)


def test_jerk_matches_finite_difference_of_acceleration():
    tr = plan_pick_and_place(WP3, V3, A3, J3, dwell_s=0.1)
    t, _, _, ddq = dense(tr, 100001)
    dt = t[1] - t[0]
    fd = np.diff(ddq, axis=0) / dt
    jm = tr.jerk((t[1:] + t[:-1]) / 2)
    agree = np.all(np.abs(fd - jm) <= 1e-6 * np.array(J3), axis=1)
    assert agree.mean() > 0.99  # only the intervals straddling a phase switch differ
    assert np.all(np.abs(jm) <= np.array(J3) * (1 + 1e-12))


def test_check_limits_names_the_joint_and_limit():
    tr = plan_pick_and_place(WP3, V3, A3, J3, dwell_s=0.1)
    check_limits(tr, V3, A3, J3)
    with pytest.raises(UserError, match=r"elbow velocity .* exceeds the limit trajectory\.v_max = 1\.5"):
        check_limits(tr, [2.0, 1.5, 1.5], A3, J3, joint_names=["base", "shoulder", "elbow"])
    with pytest.raises(UserError, match=r"joint 1 acceleration"):
        check_limits(tr, V3, [6.0, 1.0, 10.0], J3)
    with pytest.raises(UserError, match=r"jerk"):
        check_limits(tr, V3, A3, 1.0)


def test_repeated_waypoint_is_a_pure_dwell():
    tr = plan_pick_and_place([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0]], 1.0, 2.0, 10.0, dwell_s=0.2)
    assert tr.segment_times_s[1] == 0.0
    t, q, dq, _ = dense(tr, 20001)
    assert np.all(np.isfinite(q)) and np.all(np.abs(dq) <= 1.0 + 1e-9)


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"waypoints_rad": [[0.0, 0.0]]}, "trajectory.waypoints has 1 waypoint"),
    ({"waypoints_rad": [0.0, 1.0]}, "trajectory.waypoints must be a list of joint vectors"),
    ({"waypoints_rad": [[0.0, 0.0], [1.0]]}, "trajectory.waypoints"),
    ({"waypoints_rad": [[0.0, 0.0], [1.0, float("nan")]]}, "trajectory.waypoints[1][1] = nan is not finite"),
    ({"v_max": 0.0}, "trajectory.v_max[0] = 0 must be > 0"),
    ({"a_max": [1.0, -2.0]}, "trajectory.a_max[1] = -2 must be > 0"),
    ({"j_max": [1.0, 2.0, 3.0]}, "trajectory.j_max has 3 entries, expected 1 or 2"),
    ({"j_max": float("inf")}, "trajectory.j_max = inf is not finite"),
    ({"v_max": "fast"}, "trajectory.v_max"),
    ({"dwell_s": [0.1, 0.2, 0.3]}, "trajectory.dwell has 3 entries, expected 1 or 2"),
    ({"dwell_s": -0.1}, "trajectory.dwell[0] = -0.1 s must be >= 0"),
    ({"cycles": 0}, "trajectory.cycles = 0"),
    ({"cycles": 1.5}, "trajectory.cycles = 1.5"),
])
def test_bad_input_names_it(kwargs, needle):
    args = {"waypoints_rad": [[0.0, 0.0], [1.0, 0.5]], "v_max": 1.0, "a_max": 2.0, "j_max": 10.0,
            "dwell_s": 0.1, "cycles": 1}
    args.update(kwargs)
    with pytest.raises(UserError) as exc:
        plan_pick_and_place(**args)
    assert needle in str(exc.value)


def test_plan_from_spec():
    spec = {"waypoints": WP3, "v_max": V3, "a_max": A3, "j_max": J3, "dwell": 0.2, "cycles": 2}
    tr = plan_from_spec(spec)
    ref = plan_pick_and_place(WP3, V3, A3, J3, 0.2, 2)
    assert tr.t_task_s == ref.t_task_s and tr.cycles == 2
    assert plan_from_spec(spec, cycles=5).cycles == 5
    with pytest.raises(UserError, match=r"^load_case\.speed is not a trajectory key"):
        plan_from_spec({**spec, "speed": 1}, where="load_case")
    with pytest.raises(UserError, match=r"trajectory\.j_max is missing"):
        plan_from_spec({k: v for k, v in spec.items() if k != "j_max"})


def test_kind_double_s_is_the_default_and_the_same_plan():
    spec = {"waypoints": WP3, "v_max": V3, "a_max": A3, "j_max": J3, "dwell": 0.2}
    same = plan_from_spec({**spec, "kind": "double_s"})
    ref = plan_from_spec(spec)
    assert np.array_equal(same.segment_times_s, ref.segment_times_s) and same.t_task_s == ref.t_task_s
    with pytest.raises(UserError, match=r"trajectory\.kind = 'time_optimal' is not 'double_s'"):
        plan_from_spec({**spec, "kind": "time_optimal"})
