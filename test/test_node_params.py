"""Bad node input through the real nodes (issue 18) and where node outputs go (issue 17): a wrong
parameter type or range, a bad --params-file or ROS argument ends a node with ONE error log line
and exit code 2 (never a traceback); a failing disk ends the recorder with one line and exit 1;
outputs with no path given go to $FLEXROBOT_DATA_DIR, never into the current directory; launch
stops on SIGINT also when started in the background."""

import json
import signal
import subprocess
import sys

import pytest
from ros_helpers import (
    MODULES,
    SIM_PARAMS,
    NodeProcess,
    decode_everything,
    launch_and_interrupt,
    nodes_stopped,
    sim_wait,
)

from flexrobot_common import topics


@pytest.fixture
def env(ros_env, tmp_path):
    """ros_env with the user data directory in the test's tmp dir."""
    ros_env["FLEXROBOT_DATA_DIR"] = str(tmp_path / "data")
    return ros_env


def run_node(name: str, ros_args: list[str], env: dict, cwd, timeout: float = 60.0):
    return subprocess.run([sys.executable, "-m", MODULES[name], "--ros-args", *ros_args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def assert_one_error_line(done, *needles: str) -> str:
    """Exit 2 and exactly one output line, an [ERROR] naming every needle; no traceback."""
    text = done.stdout + done.stderr
    lines = [line for line in text.splitlines() if line.strip()]
    assert done.returncode == 2, text
    assert "Traceback" not in text, text
    assert len(lines) == 1 and "[ERROR]" in lines[0], text
    for needle in needles:
        assert needle in lines[0], (needle, text)
    return lines[0]


@pytest.mark.parametrize("name, args, needles", [
    ("sim_node", ["-p", "cycles:=abc"], ["cycles", "'abc'", "an integer >= 0"]),
    ("sim_node", ["-p", "cycles:=-1"], ["cycles", "-1", ">= 0"]),
    ("sim_node", ["-p", "rate_hz:=0.0"], ["rate_hz", "0.0", "> 0"]),
    ("sim_node", ["-p", "batch_size:=0"], ["batch_size", "0", ">= 1"]),
    ("sim_node", ["-p", "real_time_factor:=-0.5"], ["real_time_factor", "-0.5", ">= 0"]),
    ("sim_node", ["-p", "chunk_s:=.nan"], ["chunk_s", "nan"]),
    ("sim_node", ["-p", "overrides:=abc"], ["overrides", "'abc'", "list of strings"]),
    ("sim_node", ["-p", "wait_for_subscribers:=[nonsense]"], ["wait_for_subscribers", "'nonsense'"]),
    ("recorder_node", ["-p", "chunk_size:=0"], ["chunk_size", "0", ">= 1"]),
    ("recorder_node", ["-p", "log_time:=wall"], ["log_time", "'wall'", "'sim' or 'receive'"]),
    ("recorder_node", ["-p", "flush_interval_s:=true"], ["flush_interval_s", "True", "a number"]),
    ("fatigue_node", ["-p", "publish_rate_hz:=-1.0"], ["publish_rate_hz", "-1.0", ">= 0"]),
    ("fatigue_node", ["-p", "angles_deg:=[a, b]"], ["angles_deg", "list of finite numbers"]),
    ("lifetime_monitor", ["-p", "design_life_s:=-1.0"], ["design_life_s", "-1.0", ">= 0"]),
    ("player_node", ["-p", "clock_period_s:=0.0"], ["clock_period_s", "> 0"]),
])
def test_a_bad_parameter_is_one_error_line_and_exit_2(name, args, needles, env, tmp_path):
    done = run_node(name, args, env, tmp_path)
    line = assert_one_error_line(done, *needles)
    assert f"[{name}]" in line
    assert [f for f in tmp_path.rglob("*") if not f.is_dir()] == []     # nothing written


def test_bad_params_files_and_ros_arguments_are_one_error_line(env, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("sim_node:\n  ros__parameters:\n    cycles: [1,\n")
    listed = tmp_path / "list.yaml"
    listed.write_text("- 1\n")
    for args, needles in ((["--params-file", str(bad)], [str(bad), "not valid YAML"]),
                          (["--params-file", str(tmp_path / "missing.yaml")], ["missing.yaml", "not found"]),
                          (["--params-file", "/dev/zero"], ["/dev/zero", "not a regular file"]),
                          (["--params-file", str(listed)], ["must map node names"]),
                          (["-p", "cycles:="], ["cycles:=", "bad ROS arguments"]),
                          (["-r", "__node:=a-b"], ["__node:=a-b", "bad ROS arguments"])):
        assert_one_error_line(run_node("sim_node", args, env, tmp_path), *needles)


def test_an_integer_for_a_float_parameter_is_accepted(env, tmp_path):
    """rclpy alone refuses flush_interval_s:=2 (INTEGER for a DOUBLE); the nodes take 2 as 2.0."""
    out = tmp_path / "r.mcap"
    rec = subprocess.Popen([sys.executable, "-m", MODULES["recorder_node"], "--ros-args", "-p", f"output:={out}",
                            "-p", "flush_interval_s:=2"], env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    try:
        line = rec.stdout.readline()
        assert "recording" in line, line
        rec.send_signal(signal.SIGINT)
        rest, _ = rec.communicate(timeout=30)
    finally:
        if rec.poll() is None:
            rec.kill()
    assert rec.returncode == 0, line + rest
    assert out.stat().st_size > 0


def test_recorder_on_a_full_disk_says_so_in_one_line_and_exits_1(env, tmp_path):
    rec = NodeProcess("recorder_node", {"output": "/dev/full", "flush_interval_s": 0.0}, env, tmp_path)
    sim = NodeProcess("sim_node", {**SIM_PARAMS, "wait_for_subscribers": sim_wait(1, 1, True)}, env, tmp_path)
    with nodes_stopped(rec, sim):
        code = rec.wait(120)
        sim.stop(signal.SIGINT, 60)
    log = rec.log
    assert code == 1, log
    assert "no loss detected" not in log and "Traceback" not in log, log
    errors = [line for line in log.splitlines() if "[ERROR]" in line]
    assert len(errors) == 1, log
    assert "/dev/full" in errors[0] and "No space left on device (ENOSPC)" in errors[0], log


def test_recorder_default_output_goes_to_the_user_data_dir(env, tmp_path):
    work = tmp_path / "cwd"
    work.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", MODULES["recorder_node"], "--ros-args", "-p",
                             f"topics:=['{topics.STRESS}']"], env=env, cwd=work, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        line = proc.stdout.readline()
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, line + rest
    written = list((tmp_path / "data").glob("flexrobot_*.mcap"))
    assert len(written) == 1 and str(written[0]) in line, line   # the full path, logged at start
    assert list(work.iterdir()) == []


def test_launch_params_dev_zero_is_one_line(env, tmp_path):
    done = subprocess.run([sys.executable, "-m", "flexrobot_sim.cli", "launch", "--params", "/dev/zero"],
                          env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stdout + done.stderr
    assert done.stderr.strip().count("\n") == 0 and "/dev/zero" in done.stderr and "Traceback" not in done.stderr
    assert done.stderr.startswith("flexrobot: error: ")


def test_launch_in_the_background_stops_on_sigint_and_writes_nothing_into_the_cwd(env, tmp_path):
    """A shell's `&` starts a job with SIGINT ignored (preexec_fn does the same); launch must still
    stop its graph on SIGINT. With no paths given, the recording and the monitor's state file go
    to the user data directory."""
    work = tmp_path / "cwd"
    work.mkdir()
    params = tmp_path / "nodes.yaml"
    params.write_text(json.dumps({"sim_node": {"ros__parameters": {"real_time_factor": 1.0, "cycles": 0}}}))
    # a shell's `&`: SIGINT ignored in the child
    code, text = launch_and_interrupt(["--params", str(params), "--record"], env, cwd=work,
                                      preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    assert code == 0, text
    assert "Ctrl-C: stopping the graph" in text
    data = tmp_path / "data"
    recorded = list(data.glob("flexrobot_*.mcap"))
    assert len(recorded) == 1 and decode_everything(recorded[0]) > 0, text
    assert (data / "lifetime_state.json").is_file(), text
    assert str(data / "lifetime_state.json") in text and str(recorded[0]) in text
    assert list(work.iterdir()) == [], text


def test_launch_record_never_replaces_its_parameter_file(env, tmp_path):
    params = tmp_path / "nodes.yaml"
    params.write_text(json.dumps({"sim_node": {"ros__parameters": {"cycles": 1}}}))
    before = params.read_bytes()
    done = subprocess.run([sys.executable, "-m", "flexrobot_sim.cli", "launch", "--params", str(params),
                           "--record", str(params)], env=env, cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2, done.stdout + done.stderr
    assert done.stderr.startswith("flexrobot: error: ") and "parameter file" in done.stderr
    assert done.stdout == "" and params.read_bytes() == before
