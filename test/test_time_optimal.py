"""Time-optimal load case (issue 13): TOPP-RA under velocity, acceleration and motor torque limits."""

import math
import sqlite3
import subprocess

import numpy as np
import pytest
from conftest import VENV_BIN
from helpers import default_spec

from flexrobot_common.errors import UserError
from flexrobot_sim.cli import main
from flexrobot_sim.dynamics.model import build_model
from flexrobot_sim.robot import load_robot, parse_robot
from flexrobot_sim.simulate import simulate
from flexrobot_sim.time_optimal import TORQUE_TOL, plan_time_optimal, rigid_motor_torques

FLEXROBOT = str(VENV_BIN / "flexrobot")
TIME_OPTIMAL = ["trajectory.kind=time_optimal", "trajectory.j_max=null"]


def one_joint_spec(J=1.0, JM=1e-4, ratio=100.0, tau=10.0, theta=1.0):
    """One vertical-axis joint turning a housing of inertia J (no gravity) with a tiny link."""
    return {"name": "one", "gravity": [0.0, 0.0, 0.0],
            "joints": [{"name": "turn", "axis": [0, 0, 1],
                        "gearbox": {"ratio": ratio, "stiffness": 1e6, "damping": 10.0, "rotor_inertia": JM,
                                    "torque_max": tau},
                        "housing": {"mass": 1.0, "inertia": [J, J, J]}, "control": {"kp": 1000.0, "kd": 50.0}}],
            "links": [{"joint": 1, "length": 0.05, "material": "EN AW-6082 T6",
                       "section": {"profile": "hollow_square", "a": 0.01, "t": 0.001}}],
            "trajectory": {"kind": "time_optimal", "waypoints": [[0.0], [theta]], "v_max": 1e3, "a_max": 1e4,
                           "smoothing": 0.0, "dwell": 0.0}}


def dense(traj, n=20001):
    t = np.linspace(0.0, traj.t_cycle_s, n)
    return t, traj.sample(t)


@pytest.fixture(scope="module")
def default_robot():
    return load_robot(overrides=TIME_OPTIMAL)


@pytest.fixture(scope="module")
def default_model(default_robot):
    return build_model(default_robot)


def test_single_joint_bang_bang_closed_form():
    J, JM, ratio, tau, theta = 1.0, 1e-4, 100.0, 10.0, 1.0
    spec = one_joint_spec(J, JM, ratio, tau, theta)
    robot = parse_robot(spec)
    link = robot.links[0]
    J_total = J + JM * ratio**2 + link.mass_kg * link.length_m**2 / 3   # housing + reflected rotor + slender link
    traj = plan_time_optimal(robot, spec["trajectory"])
    T = 2.0 * np.sqrt(theta * J_total / tau)
    assert traj.segment_times_s[0] == pytest.approx(T, rel=1e-2)
    assert traj.segment_times_s[0] == pytest.approx(T, rel=1e-4)      # TOPP-RA is far better than 1 %
    t, (q, dq, ddq) = dense(traj)
    assert q[0, 0] == 0.0 and traj.sample(traj.segment_times_s[0])[0][0] == pytest.approx(theta, abs=1e-12)
    tau_m = rigid_motor_torques(build_model(robot), q, dq, ddq)
    assert np.abs(tau_m).max() <= 1.01 * tau
    assert np.abs(tau_m).max() >= 0.99 * tau       # bang-bang: the limit is reached


def test_smoothing_adds_its_length_and_bounds_the_jerk():
    spec = one_joint_spec()
    robot = parse_robot(spec)
    raw = plan_time_optimal(robot, spec["trajectory"])
    smooth = plan_time_optimal(robot, dict(spec["trajectory"], smoothing=0.1))
    assert smooth.segment_times_s[0] == pytest.approx(raw.segment_times_s[0] + 0.1, rel=1e-3)
    peaks = smooth.peaks()
    a = raw.peaks()["acceleration"][0]
    # moving average of a bang-bang acceleration +a/-a over 0.1 s: jerk <= 2 a / 0.1
    assert peaks["jerk"][0] <= 2 * a / 0.1 * (1 + 1e-6)
    assert peaks["acceleration"][0] <= a * (1 + 1e-9)
    t, (q, dq, ddq) = dense(smooth)
    assert np.abs(np.diff(ddq[:, 0])).max() < 0.01 * a      # no acceleration step any more


def test_default_robot_motor_torque_within_limit_at_every_sample(default_robot, default_model):
    limits = np.array([j.gearbox.torque_max_nm for j in default_robot.joints])
    for scale in (1.0, 0.2):         # loose, and binding for the base and the shoulder
        traj = plan_time_optimal(default_robot, dict(default_robot.trajectory_spec, torque_scale=scale),
                                 model=default_model)
        t = np.arange(0.0, traj.t_cycle_s, 1e-3)
        tau = rigid_motor_torques(default_model, *traj.sample(t))
        assert np.all(np.abs(tau) <= 1.01 * scale * limits)
        assert np.all(np.abs(tau) <= (1 + TORQUE_TOL) * scale * limits * (1 + 1e-6))
        if scale < 1:
            assert (np.abs(tau).max(axis=0) / (scale * limits)).max() > 0.97    # the torque limit binds


def test_no_slower_than_double_s_and_faster_when_torque_is_loose(default_robot, default_model):
    double_s = load_robot().trajectory()
    spec = default_robot.trajectory_spec
    same = plan_time_optimal(default_robot, spec, model=default_model)
    assert same.t_cycle_s <= double_s.t_cycle_s
    loose = plan_time_optimal(default_robot, dict(spec, torque_scale=10.0), model=default_model)
    assert loose.t_cycle_s < double_s.t_cycle_s * 0.97
    # loose torque: a trapezoid in the path parameter plus the smoothing, V, A the path limits
    d = np.abs(np.diff(np.array(spec["waypoints"]), axis=0))[0]
    V = min(np.array(spec["v_max"]) / d)
    A = min(np.array(spec["a_max"]) / d)
    assert loose.segment_times_s == pytest.approx(1 / V + V / A + 0.05, rel=1e-3)
    tight = plan_time_optimal(default_robot, dict(spec, torque_scale=0.2), model=default_model)
    assert tight.segment_times_s.min() > loose.segment_times_s.max() * 1.01      # the torque limit costs time
    for traj in (same, loose, tight):
        peaks = traj.peaks()
        assert np.all(peaks["velocity"] <= np.array(spec["v_max"]) * (1 + 1e-9))
        assert np.all(peaks["acceleration"] <= np.array(spec["a_max"]) * (1 + 1e-9))


def test_simulation_runs_the_time_optimal_plan():
    spec = default_spec()
    spec["trajectory"] = {"kind": "time_optimal", "waypoints": [[0.0, 0.3, -0.6], [0.3, 0.4, -0.8]],
                          "v_max": [2.0, 2.0, 3.0], "a_max": [10.0, 10.0, 15.0], "dwell": 0.1}
    robot = parse_robot(spec)
    traj = robot.trajectory()
    res = simulate(robot)
    assert res.t_task_s == pytest.approx(traj.t_cycle_s)
    q, dq, ddq = traj.sample(res.t_s)
    assert np.array_equal(res.q_d_rad[1:-1], q[1:-1])
    assert 0.02 < res.J_osc_m < 0.5            # the static sag alone is 24 mm


@pytest.mark.parametrize("override, needle", [
    (["trajectory.kind=time_optimal"], "trajectory.j_max is not a key of kind time_optimal"),
    (TIME_OPTIMAL + ["trajectory.torque_scale=0.05"], "respects the motor torque limits"),
    (TIME_OPTIMAL + ["trajectory.smoothing=-1"], "trajectory.smoothing"),
    (["trajectory.kind=fastest"], "trajectory.kind = 'fastest' is not one of"),
])
def test_bad_time_optimal_input_is_one_line_exit_2(override, needle, capsys):
    args = [a for o in override for a in ("--set", o)]
    if override[0].endswith("fastest"):      # one in a real process, the others through the same entry point
        out = subprocess.run([FLEXROBOT, "trajectory", *args], capture_output=True, text=True, timeout=120)
        code, err = out.returncode, out.stderr
    else:
        code, err = main(["trajectory", *args]), capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("flexrobot: error:")
    assert needle in err
    with pytest.raises(UserError):
        load_robot(overrides=override).trajectory()


# --- the study plans the load case once, for its reference configuration -----------------------
T1 = "links.1.section.t"


def time_optimal_robot_file(tmp_path):
    """The default robot with a torque-limited time-optimal load case (the base binds)."""
    import yaml

    spec = default_spec()
    spec["trajectory"] = {"kind": "time_optimal", "waypoints": spec["trajectory"]["waypoints"],
                          "v_max": spec["trajectory"]["v_max"], "a_max": spec["trajectory"]["a_max"],
                          "dwell": 0.5}
    spec["joints"][0]["gearbox"]["torque_max"] = 30.0       # the base's torque binds: its inertia matters
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def reference_study_spec(robot_file):
    from flexrobot_sim.study.spec import parse_study

    return parse_study({"study": {"name": "to", "robot": str(robot_file),
                                  "parameters": [{"key": T1, "label": "t1", "unit": "mm", "values": [0.002, 0.006]}],
                                  "reference": {T1: 0.004}, "fatigue": {"required_life_h": 1.0}}})


def load_case_evaluate(task):
    """Evaluates nothing but the load case the configuration is given (the study machinery is real)."""
    robot = load_robot(task["robot_path"], task["overrides"])
    traj = robot.trajectory()
    return dict(c=task["c"], params=task["params"], status="ok", mass_kg=robot.mass_kg, J_osc_m=traj.t_cycle_s,
                t_task_s=traj.t_cycle_s, mcap=task["mcap"], point_materials={}, wall_s=0.0,
                kind=robot.trajectory_spec["kind"])


def no_fatigue(task):
    return dict(c=task["c"], status="ok", lifetime_s=math.inf, critical_point="", points=[], wall_s=0.0)


def test_study_plans_the_reference_trajectory_once_and_resume_reuses_it(tmp_path, default_model):
    from flexrobot_sim.study.results import read_csv
    from flexrobot_sim.study.runner import Progress, run_study

    robot_file = time_optimal_robot_file(tmp_path)
    spec = reference_study_spec(robot_file)
    out = tmp_path / "study"
    kw = dict(evaluate_fn=load_case_evaluate, fatigue_fn=no_fatigue, validate=False, figures=False,
              progress=Progress(enabled=False), workers=1)
    run_study(spec, out, **kw)
    stored = out / "trajectory.csv"
    reference = load_robot(robot_file, {T1: 0.004}).trajectory()
    thin = load_robot(robot_file, {T1: 0.002}).trajectory()
    assert reference.t_cycle_s - thin.t_cycle_s > 0.01        # planned on its own, a thin arm would be faster
    rows = read_csv(out / "results.csv")
    assert len(rows) == 2
    for row in rows:
        assert float(row["t_task_s"]) == pytest.approx(reference.t_cycle_s, abs=1.5e-3)   # the reference's, at 1 kHz
    before = stored.read_bytes()
    with sqlite3.connect(out / "study.sqlite") as db:                      # forget one configuration
        db.execute("DELETE FROM configs WHERE c = 2")
    run_study(spec, out, resume=True, **kw)
    assert stored.read_bytes() == before
    assert [r["t_task_s"] for r in read_csv(out / "results.csv")] == [r["t_task_s"] for r in rows]
