"""Physically absurd and huge robot input (issue 18), through the real `flexrobot` command: one
line `flexrobot: error: ...` naming the key, exit code 2, no traceback, nothing written; doubtful
but possible runs finish with one `flexrobot: warning: ...` line."""

import json
import math
import subprocess

import numpy as np
import pytest
import yaml
from conftest import VENV_BIN
from helpers import BETA_L, S355, single_link_spec, tube

FLEXROBOT = str(VENV_BIN / "flexrobot")


def run(*args, timeout=300):
    return subprocess.run([FLEXROBOT, *map(str, args)], capture_output=True, text=True, timeout=timeout)


def assert_one_line_error(done, *fragments, absent=()):
    assert done.returncode == 2, (done.returncode, done.stderr[-2000:])
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexrobot: error: "), done.stderr[-2000:]
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    for f in absent:
        assert f not in lines[0], (f, lines[0])
    assert done.stdout == ""
    return lines[0]


def write_robot(tmp_path, spec):
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


# ----------------------------------------------------------------------------- silently wrong before
def test_a_motor_too_weak_to_hold_the_arm_is_refused_naming_the_joint():
    # before: the arm fell through its limits, J_osc 2178 mm, exit 0
    line = assert_one_line_error(run("simulate", "--set", "joints.2.gearbox.torque_max=1e-6"),
                                 "joints.2.gearbox.torque_max", "shoulder", "gravity")
    # the gravity torque named is the rigid arm's at q_d(0): below the 400 N m the default shoulder has
    needs = float(line.split("needs ")[1].split(" N m")[0])
    assert 10.0 < needs < 400.0


def test_a_motor_saturated_for_much_of_the_task_gives_one_warning_line():
    # 70 N m holds the start pose (65.8 N m) but not the motion: the run completes, with a warning
    done = run("simulate", "--set", "joints.2.gearbox.torque_max=70", "--json")
    assert done.returncode == 0, done.stderr[-2000:]
    warnings = [ln for ln in done.stderr.splitlines() if ln.startswith("flexrobot: warning: ")]
    assert len(warnings) == 1 and "shoulder" in warnings[0] and "torque limit 70 N m" in warnings[0], done.stderr
    assert "Traceback" not in done.stderr
    s = json.loads(done.stdout)            # stdout stays clean JSON
    assert math.isfinite(s["J_osc_m"])


def test_a_robot_without_elastic_links_is_refused():
    # before: exit 0, "20 kg", no stresses at all
    assert_one_line_error(run("simulate", "--set", "links=[]"), "links", "at least one elastic link")


def test_waypoints_with_too_few_joints_are_blamed_on_the_waypoints():
    # before: "trajectory.v_max has 3 entries, expected 1 or 2"
    assert_one_line_error(run("simulate", "--set", "trajectory.waypoints=[[0, 0.1], [1, 0.5]]"),
                          "trajectory.waypoints", "2 joint values", "3 joints", absent=("v_max",))


def test_modes_pose_outside_the_joint_limits_is_refused():
    # before: frequencies of a pose the robot cannot reach, exit 0
    assert_one_line_error(run("modes", "--pose", "0,3,0"), "shoulder", "joints.2.limits", "1.6")


def test_a_study_whose_every_configuration_is_skipped_exits_2_and_writes_nothing(tmp_path):
    study = tmp_path / "study.yaml"
    study.write_text(yaml.safe_dump({"study": {
        "name": "nothing-left", "parameters": [{"key": "links.1.section.t", "values": [0.002, 0.003]}],
        "constraints": ["links.1.section.t > 0.01"]}}))
    out = tmp_path / "out"
    assert_one_line_error(run("study", study, "-o", out), "constraints exclude all 2 configurations",
                          "links.1.section.t > 0.01")
    assert not out.exists()


# ----------------------------------------------------------------------------- tracebacks before
def test_huge_link_length_and_payload_are_one_line_each():
    # before: numpy LinAlgError tracebacks (infs and NaNs in the mass matrix)
    assert_one_line_error(run("simulate", "--set", "links.1.length=1e12"), "links.1.length", "100 m")
    assert_one_line_error(run("simulate", "--set", "payload.mass=1e300"), "payload.mass", "kg")


def test_a_run_too_big_for_memory_is_refused_before_allocating():
    # before: _ArrayMemoryError traceback (23.6 GiB for the time axis alone)
    for args in (("--cycles", "1000000"), ("--rate", "1e9")):
        line = assert_one_line_error(run("simulate", *args), "GiB", "--cycles", "--rate")
        need_gib = float(line.split("about ")[1].split(" GiB")[0])
        samples = float(line.split(" for ")[1].split(" samples")[0])
        # 3.17 s per cycle x 1e6 cycles x 1 kHz (or 1e9 Hz x 1 cycle), of a few hundred values each
        assert samples == pytest.approx(3.1708e9, rel=1e-3)
        assert samples * 8 * 100 / 2**30 < need_gib < samples * 8 * 1000 / 2**30
    assert_one_line_error(run("simulate", "--set", "simulation.rate_hz=1e9"), "simulation.rate_hz", "Hz")


def test_absurd_pd_gains_are_refused_with_the_bound():
    # before: IntegrationError traceback "no static equilibrium ... The solution converged."
    line = assert_one_line_error(run("simulate", "--set", "joints.3.control.kp=1e12"),
                                 "joints.3.control.kp", "joints.3.gearbox.stiffness", absent=("converged",))
    assert "bound 5e+09" in line          # 1e6 x the elbow's gear stiffness 5e3 N m/rad
    assert_one_line_error(run("simulate", "--set", "joints.3.control.kd=1e9"), "joints.3.control.kd",
                          "damping ratio")


def test_a_diverging_simulation_is_one_line_naming_time_and_coordinate(tmp_path):
    # the linear beam (no geometric stiffening) spun above its first bending frequency diverges
    # (test_sim_rotating); before: IntegrationError traceback, exit 1
    A, I = tube(0.02, 0.001)
    w1 = 1.8751041**2 * math.sqrt(S355["E"] * I / (S355["rho"] * A))
    omega, t_up = 1.5 * w1, 0.4
    a_max = 2 * omega / t_up
    spec = single_link_spec(n_v=4, n_w=2, n_t=2, L=1.0, a=0.02, t=0.001, axis=(0, 0, 1), stiffening=False,
                            waypoints=((0.0,), (omega * (t_up + 1.0),)), v_max=omega, a_max=a_max,
                            j_max=a_max / (0.25 * t_up), dwell=0.1, damping=0.005)
    line = assert_one_line_error(run("simulate", "--robot", write_robot(tmp_path, spec)), "diverged",
                                 "link1.")
    t_fail = float(line.split("t = ")[1].split(" s")[0])
    assert 0.0 < t_fail < 1.5


def test_modes_with_the_documented_maximum_of_shape_functions(tmp_path):
    # before: a raw scipy LinAlgError at 12 polynomial shape functions (the documented maximum)
    assert_one_line_error(run("modes", "--set", "simulation.shape_functions.v=12"), "at most 8", "kind: eigen")
    # 12 beam eigenfunctions work, and give the clamped-free bending frequencies (beta_n L)^2 / L^2 sqrt(EI / rho A)
    L = 0.6
    spec = single_link_spec(n_v=12, n_w=1, n_t=1, L=L, kind="eigen")   # w, theta: 1, no degenerate pairs
    done = run("modes", "--robot", write_robot(tmp_path, spec), "--json")
    assert done.returncode == 0, done.stderr[-2000:]
    modes = json.loads(done.stdout)
    names = modes["coordinates"]
    f_v = np.array([m["frequency_hz"] for m in modes["modes"]
                    if names[int(np.abs(m["shape"]).argmax())].startswith("link1.v")])
    A, I = tube()
    exact = BETA_L**2 / L**2 * math.sqrt(S355["E"] * I / (S355["rho"] * A)) / (2 * math.pi)
    assert f_v.size >= 3
    assert np.abs(f_v[:3] / exact[:3] - 1).max() < 0.005


@pytest.mark.parametrize("override, key", [
    ("links.1.section.a=1.0e+12", "links.1.section.a"),
    ("links.1.section.t=1.0e-300", "links.1.section.t"),
    ("joints.3.gearbox.stiffness=1e300", "joints.3.gearbox.stiffness"),     # before: LinAlgError
    ("joints.3.gearbox.ratio=1e300", "joints.3.gearbox.ratio"),             # before: OverflowError
    ("joints.3.gearbox.rotor_inertia=1e-300", "joints.3.gearbox.rotor_inertia"),
    ("joints.3.housing.inertia=[1e300, 1e300, 1e300]", "joints.3.housing.inertia"),  # before: LinAlgError
    ("simulation.structural_damping=1e300", "simulation.structural_damping"),  # before: exit 0
    ("simulation.substeps=1000000000", "simulation.substeps"),
])
def test_values_beyond_physical_bounds_are_one_line_naming_the_key(override, key):
    assert_one_line_error(run("simulate", "--set", override), key)


def test_a_section_size_written_without_a_dot_is_a_number():
    # YAML 1.1 reads 3e-3 as a string; before: "links.1.section.t = '3e-3' must be a number in m"
    done = run("modes", "--set", "links.1.section.t=3e-3", "--json")
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout)["modes"][0]["frequency_hz"] > 0


@pytest.mark.parametrize("count", ["0", "-3"])
def test_modes_count_below_one_is_refused(count):
    assert_one_line_error(run("modes", "--count", count), "--count", "at least 1")
