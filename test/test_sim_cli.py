"""`flexrobot simulate` / `flexrobot modes` and the simulate/stream contract of INTERFACES.md."""

import json
import subprocess

import numpy as np
import pytest
from conftest import VENV_BIN
from helpers import default_spec

from flexrobot_sim.robot import load_robot, parse_robot
from flexrobot_sim.simulate import simulate, stream

FLEXROBOT = str(VENV_BIN / "flexrobot")


def run(*args):
    return subprocess.run([FLEXROBOT, *args], capture_output=True, text=True, timeout=300)


def short_robot():
    spec = default_spec()
    spec["trajectory"]["waypoints"] = [[0.0, 0.3, -0.6], [0.3, 0.4, -0.8]]
    spec["trajectory"]["dwell"] = 0.1
    return parse_robot(spec)


def test_stream_chunks_concatenate_to_simulate():
    robot = short_robot()
    whole = simulate(robot, cycles=2)
    chunks = list(stream(robot, chunk_s=0.137, cycles=2))
    assert len(chunks) > 3
    for field in ("t_s", "q_M_rad", "q_A_rad", "q_e", "dq_e", "tau_motor_nm", "ee_error_m", "section_loads",
                  "sigma_pa", "tau_pa"):
        joined = np.concatenate([getattr(c, field) for c in chunks])
        assert np.array_equal(joined, getattr(whole, field)), field
    ends = [e for c in chunks for e in c.cycle_end_s]
    assert ends == pytest.approx(whole.cycle_end_s)
    assert len(whole.cycle_end_s) == 2 and whole.t_task_s == pytest.approx(whole.cycle_end_s[-1])
    assert max(c.J_osc_m for c in chunks) == pytest.approx(whole.J_osc_m, rel=0, abs=0)


def test_sim_result_contract():
    robot = short_robot()
    r = simulate(robot)
    n = r.t_s.size
    assert r.t_s[0] == 0.0 and np.allclose(np.diff(r.t_s), 1e-3)
    assert r.t_s[-1] >= r.t_task_s > r.t_s[-2]
    assert r.joint_names == ["base", "shoulder", "elbow"]
    assert r.elastic_names[:3] == ["link1.v1", "link1.v2", "link1.v3"] and "link2.theta2" in r.elastic_names
    assert r.section_load_names[:6] == [f"link1.root.{c}" for c in ("N", "Qy", "Qz", "Mx", "My", "Mz")]
    assert r.stress_point_names[0] == "link1.root.c1" and len(r.stress_point_names) == 8
    assert r.sigma_pa.shape == (n, 8) and r.section_loads.shape == (n, 12) and r.q_e.shape == (n, 16)
    assert np.allclose(r.ee_error_m, r.ee_desired_m - r.ee_actual_m)
    assert r.J_osc_m == pytest.approx(np.linalg.norm(r.ee_error_m, axis=1).max())
    assert r.point_materials["link2.root.c3"] == robot.links[1].material.name == "EN AW-6082 T6"
    assert r.mass_kg == pytest.approx(robot.mass_kg)
    assert np.all(np.abs(r.tau_motor_nm) <= np.array([j.gearbox.torque_max_nm for j in robot.joints]))
    assert load_robot().to_yaml() != r.robot_yaml   # the effective description, with the edits
    assert parse_robot(__import__("yaml").safe_load(r.robot_yaml)).trajectory_spec == robot.trajectory_spec


def test_cli_simulate_json_and_mcap(tmp_path):
    out = tmp_path / "run.mcap"
    done = run("simulate", "--set", "trajectory.waypoints=[[0, 0.3, -0.6], [0.3, 0.4, -0.8]]",
               "--set", "trajectory.dwell=0.1", "--set", "links.1.section.t=0.003", "--json", "-o", str(out))
    assert done.returncode == 0, done.stderr
    s = json.loads(done.stdout)
    assert s["mass_kg"] == pytest.approx(load_robot(overrides=["links.1.section.t=0.003"]).mass_kg)
    assert 0 < s["J_osc_m"] < 0.1
    assert set(s["peak_stress_pa"]) >= {"link1.root.c1", "link2.root.c4"}
    assert out.stat().st_size > 10000
    from mcap.reader import make_reader

    with open(out, "rb") as fh:
        topics = {ch.topic for ch in make_reader(fh).get_summary().channels.values()}
    assert "/flexrobot/stress" in topics


def test_cli_text_and_errors():
    done = run("simulate", "--set", "trajectory.waypoints=[[0, 0.3, -0.6], [0.1, 0.3, -0.6]]",
               "--set", "trajectory.dwell=0.05")
    assert done.returncode == 0, done.stderr
    assert "J_osc" in done.stdout and "MPa" in done.stdout and "link1.root.c1" in done.stdout
    bad = run("simulate", "--set", "links.1.section.t=0.02")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert bad.stderr.strip().startswith("flexrobot: error:") and "links.1.section.t" in bad.stderr
    bad = run("simulate", "--set", "links.1.sektion.t=0.003")
    assert bad.returncode == 2 and "links.1.sektion" in bad.stderr


def test_cli_modes():
    done = run("modes", "--pose", "0,0.3,-0.6", "--json")
    assert done.returncode == 0, done.stderr
    d = json.loads(done.stdout)
    f = np.array([m["frequency_hz"] for m in d["modes"]])
    assert np.all(np.diff(f) >= 0) and f[0] > 1.0
    assert len(d["modes"][0]["shape"]) == len(d["coordinates"]) == 3 + 16
    text = run("modes")
    assert text.returncode == 0 and "Hz" in text.stdout
    bad = run("modes", "--pose", "0,1")
    assert bad.returncode == 2 and "--pose" in bad.stderr


def test_motor_torque_saturates():
    spec = short_robot().spec
    spec = __import__("copy").deepcopy(spec)
    # above the shoulder's 67.8 N m holding torque at the start (below it the run is refused),
    # below the 87.5 N m peak the motion needs
    spec["joints"][1]["gearbox"]["torque_max"] = 72.0
    r = simulate(parse_robot(spec))
    assert np.abs(r.tau_motor_nm[:, 1]).max() == pytest.approx(72.0, rel=0, abs=1e-12)
    assert r.J_osc_m > simulate(short_robot()).J_osc_m     # the weak motor lags the motion
