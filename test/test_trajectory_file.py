"""A user's own load case (issue 13): `trajectory: {kind: file, path, topic}` from CSV or MCAP."""

import json
import math
import subprocess

import numpy as np
import pytest
import yaml
from conftest import VENV_BIN
from helpers import default_spec

from flexrobot_common import cdr
from flexrobot_sim.bag import write_run_mcap
from flexrobot_sim.cli import main
from flexrobot_sim.robot import parse_robot
from flexrobot_sim.simulate import simulate
from flexrobot_sim.trajectory_file import read_trajectory_csv, write_trajectory_csv

FLEXROBOT = str(VENV_BIN / "flexrobot")
Q0 = np.array([0.0, 0.3, -0.6])
AMP = np.array([0.05, 0.04, -0.03])
OMEGA = 2 * math.pi / 0.4                 # one period in 0.4 s


def sine(t):
    s, c = np.sin(OMEGA * t)[:, None], np.cos(OMEGA * t)[:, None]
    return Q0 + AMP * s, AMP * OMEGA * c, -AMP * OMEGA**2 * s


def file_robot(path, **extra):
    spec = default_spec()
    spec["trajectory"] = {"kind": "file", "path": str(path), **extra}
    return parse_robot(spec)


def short_robot():
    spec = default_spec()
    spec["trajectory"].update(waypoints=[[0.0, 0.3, -0.6], [0.2, 0.4, -0.8]], dwell=0.1)
    return parse_robot(spec)


def test_csv_sine_round_trip_gives_the_analytic_q_d(tmp_path):
    t = np.arange(0.0, 0.4 + 1e-12, 0.01)               # 100 Hz, resampled to the 1 kHz simulation
    path = tmp_path / "sine.csv"
    write_trajectory_csv(path, t, *sine(t))
    back = read_trajectory_csv(path, ["a", "b", "c"])
    assert np.array_equal(back.t_s, t) and np.array_equal(back.q_rad, sine(t)[0])
    robot = file_robot(path, cycles=2)
    res = simulate(robot, cycles=2)
    q, dq, _ = sine(res.t_s)
    assert res.t_task_s == pytest.approx(0.8, abs=1e-12)
    assert np.abs(res.q_d_rad - q).max() < 1e-6
    assert np.abs(res.dq_d_rad_s - dq).max() < 1e-4 * np.abs(dq).max()
    assert len(res.cycle_end_s) == 2


def test_csv_without_velocities_is_a_clamped_spline(tmp_path):
    t = np.linspace(0.0, 1.0, 201)
    q = Q0 + np.outer(0.5 * (1 - np.cos(math.pi * t)), [0.1, 0.05, -0.05])    # rest to rest
    path = tmp_path / "rest.csv"
    write_trajectory_csv(path, t, q)
    traj = file_robot(path).trajectory()
    tt = np.linspace(0.0, 1.0, 1001)
    qd, dqd, _ = traj.sample(tt)
    exact = Q0 + np.outer(0.5 * (1 - np.cos(math.pi * tt)), [0.1, 0.05, -0.05])
    assert np.abs(qd - exact).max() < 1e-7
    assert np.all(dqd[0] == 0) and np.abs(dqd[-1]).max() < 1e-12     # clamped ends: at rest


def test_mcap_recording_as_trajectory_reproduces_j_osc(tmp_path):
    robot = short_robot()
    first = simulate(robot)
    run = tmp_path / "run.mcap"
    write_run_mcap(run, first)
    again = simulate(file_robot(run))
    assert again.t_task_s == pytest.approx(first.t_task_s, abs=1e-9)
    assert np.abs(again.q_d_rad - first.q_d_rad).max() < 1e-9
    assert again.J_osc_m == pytest.approx(first.J_osc_m, rel=1e-3)


def test_joint_state_mcap_is_matched_by_name(tmp_path):
    """A JointState log with the joints in another order and an extra joint."""
    from mcap.writer import Writer

    t = np.linspace(0.0, 0.5, 51)
    q = Q0 + np.outer(0.5 * (1 - np.cos(2 * math.pi * t / 0.5)), [0.1, 0.05, -0.05])
    path = tmp_path / "log.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", b"")
        cid = w.register_channel("/robot/joint_states", "cdr", sid)
        for k, tk in enumerate(t):
            ns = int(round((100.0 + tk) * 1e9))
            data = cdr.encode_joint_state(ns, ["gripper", "elbow", "base", "shoulder"],
                                          [0.0, q[k, 2], q[k, 0], q[k, 1]])
            w.add_message(cid, log_time=ns, data=data, publish_time=ns)
        w.finish()
    traj = file_robot(path, topic="/robot/joint_states").trajectory()
    qd, _, _ = traj.sample(t)
    assert traj.t_cycle_s == pytest.approx(0.5, abs=1e-9)
    assert np.abs(qd - q).max() < 1e-12
    err = _trajectory_cli(tmp_path, {"kind": "file", "path": str(path), "topic": "/nope"})
    assert "no topic '/nope'" in err


def _trajectory_cli(tmp_path, traj, *, capsys=None):
    """`flexrobot trajectory --robot FILE` with `traj` as the load case: in a subprocess, or (capsys
    given) through the same entry point in this process, which is faster on a loaded machine."""
    spec = default_spec()
    spec["trajectory"] = traj
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text(yaml.safe_dump(spec))
    args = ["trajectory", "--robot", str(robot_file)]
    if capsys is None:
        out = subprocess.run([FLEXROBOT, *args], capture_output=True, text=True, timeout=120)
        code, stderr = out.returncode, out.stderr
    else:
        code = main(args)
        stderr = capsys.readouterr().err
    assert code == 2, stderr
    assert stderr.startswith("flexrobot: error:") and stderr.count("\n") == 1, stderr
    return stderr


@pytest.mark.parametrize("rows, needle", [
    ("t,q1,q2,q3\n0,0,0.3,-0.6\n0.2,0,0.3,-0.6\n0.1,0,0.3,-0.6\n", "time goes back or repeats at sample 3"),
    ("t,q1,q2,q3\n0,0,0.3,-0.6\n0.1,nan,0.3,-0.6\n", "q of base is nan"),
    ("t,q1,q3\n0,0,-0.6\n0.1,0,-0.6\n", "header lacks column 'q2' (joint shoulder)"),
    ("t,q1,q2,q3\n0,0,0.3,-0.6\n1,0,1.7,-0.6\n2,0,0.3,-0.6\n", "shoulder position"),
    ("t,q1,q2,q3\n0,0,0.3,-0.6\n0.05,1.0,0.3,-0.6\n", "base speed"),
    ("t,q1,q2,q3,x\n0,0,0.3,-0.6,1\n", "unknown column 'x'"),
    ("t,q1,q2,q3\n0,0,0.3,-0.6\n0.1,0,0.3,abc\n", "'abc' is not a number"),
])
def test_bad_csv_is_one_line_exit_2(tmp_path, rows, needle, capsys):
    path = tmp_path / "bad.csv"
    path.write_text(rows)
    err = _trajectory_cli(tmp_path, {"kind": "file", "path": "bad.csv"}, capsys=capsys)   # relative to the robot file
    assert needle in err


def test_beyond_limit_names_joint_time_and_value(tmp_path):
    path = tmp_path / "over.csv"
    path.write_text("t,q1,q2,q3,dq1,dq2,dq3\n0,0,0.3,-0.6,0,0,0\n1,0,1.7,-0.6,0,0,0\n2,0,0.3,-0.6,0,0,0\n")
    err = _trajectory_cli(tmp_path, {"kind": "file", "path": str(path)})
    assert "shoulder position 1.7 rad at t = 1 s" in err and "joints.2.limits" in err


def test_cycles_need_a_periodic_file(tmp_path, capsys):
    path = tmp_path / "open.csv"
    path.write_text("t,q1,q2,q3\n0,0,0.3,-0.6\n1,0.1,0.3,-0.6\n")
    err = _trajectory_cli(tmp_path, {"kind": "file", "path": str(path), "cycles": 3}, capsys=capsys)
    assert "not periodic" in err and "base" in err
    res = simulate(file_robot(path))           # once, it is fine: it rests at its end pose
    assert res.q_d_rad[-1, 0] == pytest.approx(0.1, abs=1e-12)


def test_trajectory_cli_output_is_a_file_load_case(tmp_path, capsys):
    """`flexrobot trajectory -o` writes the plan at the step rate; read back it is the same load case,
    its dwells found again, and -o may not replace the trajectory file it read."""
    out = tmp_path / "plan.csv"
    assert main(["trajectory", "--json", "-o", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    planned = parse_robot(default_spec()).trajectory()
    assert doc["t_cycle_s"] == pytest.approx(planned.t_cycle_s) and doc["kind"] == "double_s"
    assert [j["name"] for j in doc["joints"]] == ["base", "shoulder", "elbow"]
    back = file_robot(out).trajectory()
    t = np.arange(0.0, planned.t_cycle_s, 1e-3)
    for a, b in zip(back.sample(t), planned.sample(t), strict=True):
        assert np.abs(a - b).max() <= 1e-9 * max(1.0, np.abs(b).max())
    assert back.segment_start_s == pytest.approx(planned.segment_start_s, abs=1e-3)
    assert back.dwell_s == pytest.approx(planned.dwell_s, abs=2.5e-3)      # found to within 2 samples
    spec = default_spec()
    spec["trajectory"] = {"kind": "file", "path": str(out)}
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text(yaml.safe_dump(spec))
    assert main(["trajectory", "--robot", str(robot_file), "-o", str(out)]) == 2
    assert "is an input of this command" in capsys.readouterr().err
