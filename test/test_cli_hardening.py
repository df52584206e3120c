"""The `flexrobot` command under bad outputs, closed or full stdout, absent viewers and endless
inputs (issue 18), and the small first-run items of issue 17: always one line, the right exit
code, no hang, and no output that replaces an input or is left torn under its final name."""

import json
import os
import re
import resource
import shutil
import signal
import socket
import subprocess
import sys

import pytest
import yaml
from conftest import REPO, VENV_BIN

from flexrobot_common.human import seconds_text

FLEXROBOT = str(VENV_BIN / "flexrobot")
SHORT = ["--set", "trajectory.waypoints=[[0, 0.3, -0.6], [0.1, 0.3, -0.6]]", "--set", "trajectory.dwell=0.05"]
LIMIT_S = 120        # a bound for "does not hang", far above what a clean refusal takes


def run(*args, timeout=LIMIT_S, **kw):
    return subprocess.run([FLEXROBOT, *map(str, args)], capture_output=True, text=True, timeout=timeout, **kw)


def one_error_line(done, *fragments, code=2):
    """The process ended with `code` and exactly one `flexrobot: error:` line holding fragments."""
    assert "Traceback" not in done.stderr, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexrobot: error: "), done.stderr
    for f in fragments:
        assert f in lines[0], lines[0]
    assert done.returncode == code, (done.returncode, done.stderr)
    return lines[0]


def file_size_limit(max_bytes):
    """preexec_fn: writes beyond max_bytes fail with EFBIG (a full disk, as the kernel reports it
    for this process), SIGXFSZ ignored so the write returns the error instead of killing us.
    Run the same command once without it first, so that numba's caches are already written."""
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, max_bytes))
    return apply


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A short run written by `simulate -o` and its --json summary."""
    out = tmp_path_factory.mktemp("run") / "run.mcap"
    done = run("simulate", *SHORT, "--json", "-o", out)
    assert done.returncode == 0, done.stderr
    return out, json.loads(done.stdout)


# --- outputs never replace an input; -o of a run is an .mcap ------------------------------------

@pytest.mark.parametrize("how", ["same name", "symlink"])
def test_output_that_is_an_input_is_refused_and_the_input_kept(tmp_path, how):
    robot = tmp_path / ("robot.mcap" if how == "same name" else "robot.yaml")
    shutil.copy(REPO / "config" / "robot.yaml", robot)
    before = robot.read_bytes()
    out = robot
    if how == "symlink":
        out = tmp_path / "out.mcap"
        out.symlink_to(robot)
    done = run("simulate", "--robot", robot, *SHORT, "-o", out)
    one_error_line(done, "input", "never replaces an input")
    assert robot.read_bytes() == before          # today: the robot file is replaced by MCAP bytes


def test_run_output_must_end_in_mcap(tmp_path):
    done = run("simulate", *SHORT, "-o", tmp_path / "run.yaml")
    one_error_line(done, "must end in .mcap")
    assert list(tmp_path.iterdir()) == []


def test_output_onto_a_device_is_refused(tmp_path):
    link = tmp_path / "full.mcap"
    link.symlink_to("/dev/full")
    done = run("simulate", *SHORT, "-o", link)
    one_error_line(done, "not a regular file")
    assert os.path.realpath(link) == "/dev/full" and not os.path.isfile("/dev/full")


def test_failed_write_leaves_the_old_run_and_no_temporary(tmp_path, short_run):
    out = tmp_path / "run.mcap"
    shutil.copy(short_run[0], out)
    before = out.read_bytes()
    done = run("simulate", *SHORT, "-o", out, preexec_fn=file_size_limit(64 << 10))
    one_error_line(done, f"cannot write {str(out)!r}", "File too large", code=1)
    assert out.read_bytes() == before            # today: a torn file under the final name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_review_output_that_cannot_be_written(tmp_path, short_run):
    warm = tmp_path / "warm"                     # numba saves its caches once, beyond the size limit
    warm.mkdir()
    assert run("review", short_run[0], "-o", warm / "r.rrd").returncode == 0
    shutil.rmtree(warm)
    out = tmp_path / "r.rrd"
    done = run("review", short_run[0], "-o", out, preexec_fn=file_size_limit(16 << 10))
    one_error_line(done, f"cannot write {str(out)!r}", code=1)
    assert list(tmp_path.iterdir()) == []


def test_review_output_that_is_the_input_is_refused(tmp_path, short_run):
    src = tmp_path / "run.rrd"
    shutil.copy(short_run[0], src)
    before = src.read_bytes()
    one_error_line(run("review", src, "-o", src), "never replaces an input")
    assert src.read_bytes() == before


def test_rosbag2_metadata_names_the_final_file_not_the_temporary(tmp_path):
    from mcap.reader import make_reader

    from flexrobot_sim.bag import write_run_mcap
    from flexrobot_sim.robot import load_robot
    from flexrobot_sim.simulate import simulate

    robot = load_robot(None, [s for s in SHORT if s != "--set"])
    tmp = tmp_path / f".c01.mcap.{os.getpid()}.part"          # how the study names a run in flight
    write_run_mcap(tmp, simulate(robot))
    with open(tmp, "rb") as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    doc = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
    assert doc["relative_file_paths"] == ["c01.mcap"] and doc["files"][0]["path"] == "c01.mcap"
    assert sorted(p.name for p in tmp_path.iterdir()) == [tmp.name]


# --- standard output: full, closed -------------------------------------------------------------

def _stress_csv(tmp_path):
    csv = tmp_path / "s.csv"
    csv.write_text("t,sigma,tau\n0,1e6,0\n0.5,2e8,0\n1,1e6,0\n1.5,2e8,0\n")
    return csv


@pytest.mark.parametrize("command", ["simulate --json", "simulate", "modes --json", "fatigue --json", "fatigue"])
def test_stdout_on_a_full_disk_is_one_line(tmp_path, command):
    args = command.split()
    args += SHORT if args[0] == "simulate" else [_stress_csv(tmp_path)] if args[0] == "fatigue" else []
    with open("/dev/full", "w") as full:
        done = subprocess.run([FLEXROBOT, *map(str, args)], stdout=full, stderr=subprocess.PIPE, text=True,
                              timeout=LIMIT_S)
    one_error_line(done, "cannot write to standard output", "No space left on device", code=1)


@pytest.mark.parametrize("command", ["simulate --json", "fatigue"])
def test_stdout_closed_by_the_reader_ends_quietly(tmp_path, command):
    args = command.split() + (SHORT if command.startswith("simulate") else [_stress_csv(tmp_path)])
    read_end, write_end = os.pipe()
    os.close(read_end)                           # the reader (`| head -c 1`) is already gone
    try:
        done = subprocess.run([FLEXROBOT, *map(str, args)], stdout=write_end, stderr=subprocess.PIPE, text=True,
                              timeout=LIMIT_S)
    finally:
        os.close(write_end)
    assert done.stderr == "" and done.returncode == 128 + signal.SIGPIPE, done.stderr


# --- no hangs: viewers that are not there, inputs that never end --------------------------------

@pytest.fixture
def bound_not_listening():
    """A local port bound by us but not listening (connections are refused, nothing answers)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        yield f"127.0.0.1:{s.getsockname()[1]}"


def test_simulate_rerun_without_a_viewer(bound_not_listening):
    for addr in ("127.0.0.1:1", bound_not_listening, f"rerun+http://{bound_not_listening}/proxy"):
        done = run("simulate", *SHORT, "--rerun", addr, timeout=60)    # today: still running after 200 s
        one_error_line(done, "no rerun viewer at", addr.removeprefix("rerun+http://").removesuffix("/proxy"))


def test_rerun_to_a_silent_listener_is_refused():
    """Something accepts TCP connections there but never answers (no rerun viewer): today the
    stream's final flush waits for ever."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(8)                              # the kernel completes the handshake; nobody reads
        addr = f"127.0.0.1:{s.getsockname()[1]}"
        done = run("simulate", *SHORT, "--rerun", addr, timeout=60)
    one_error_line(done, "no rerun viewer at", addr, "no answer within")


def test_review_connect_without_a_viewer(short_run, bound_not_listening):
    done = run("review", short_run[0], "--connect", bound_not_listening, timeout=60)
    one_error_line(done, "no rerun viewer at", bound_not_listening)


def test_study_rerun_without_a_viewer_leaves_no_study(tmp_path):
    done = run("study", "-o", tmp_path / "out", "--rerun", "127.0.0.1:1", timeout=60)
    one_error_line(done, "no rerun viewer at", "127.0.0.1:1")
    assert not (tmp_path / "out").exists()


def _fifo(tmp_path, name):
    path = tmp_path / name
    os.mkfifo(path)
    return path


@pytest.mark.parametrize("case", ["robot /dev/zero", "robot fifo", "study /dev/zero", "materials /dev/zero",
                                  "fatigue csv fifo", "fatigue mcap fifo", "review fifo"])
def test_endless_inputs_are_refused_at_once(tmp_path, case, short_run):
    what, _, source = case.rpartition(" ")
    if what == "robot":
        path = "/dev/zero" if source == "/dev/zero" else _fifo(tmp_path, "robot.yaml")
        args = ["simulate", "--robot", path, *SHORT]
    elif what == "study":
        args = ["study", "/dev/zero", "-o", tmp_path / "out"]
    elif what == "materials":
        args = ["fatigue", short_run[0], "--materials", "/dev/zero"]
    elif what.startswith("fatigue"):
        args = ["fatigue", _fifo(tmp_path, "s." + what.split()[1])]
    else:
        args = ["review", _fifo(tmp_path, "run.mcap"), "-o", tmp_path / "r.rrd"]
    done = run(*args, timeout=60)                # today: reads /dev/zero until memory runs out
    one_error_line(done, "not a regular file")


# --- issue 17: one name, one number format --------------------------------------------------------

def test_simulate_json_names_the_robot(short_run, tmp_path):
    assert short_run[1]["robot"] == "flexrobot-3dof"
    spec = yaml.safe_load((REPO / "config" / "robot.yaml").read_text())
    robot = tmp_path / "reordered.yaml"           # same robot, `control:` written first
    robot.write_text(yaml.safe_dump({"control": spec.pop("control"), **spec}, sort_keys=False))
    done = run("simulate", "--robot", robot, *SHORT, "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["robot"] == "flexrobot-3dof"     # was "{gravity_compensation: true}"


def test_t_task_reads_the_same_in_simulate_and_fatigue(short_run, tmp_path):
    path, summary = short_run
    text = seconds_text(summary["t_task_s"])
    sim = run("simulate", *SHORT)
    assert sim.returncode == 0 and f"task: {text} s" in sim.stdout
    fat = run("fatigue", path, "--no-periodic")
    assert fat.returncode == 0, fat.stderr
    row = next(line for line in fat.stdout.splitlines() if "link1.root.c1" in line)
    cells = [c.strip() for c in re.split("[│|]", row) if c.strip()]
    assert text in cells, (text, cells)                   # was 0.735 s here and 0.73496 s there


def test_setup_py_install_data_warns_of_nothing(tmp_path):
    done = subprocess.run([sys.executable, "setup.py", "-q", "install_data", "--install-dir", str(tmp_path),
                           "--force"], cwd=REPO, capture_output=True, text=True, timeout=LIMIT_S)
    assert done.returncode == 0, done.stderr
    assert "Warning" not in done.stderr and "deprecated" not in done.stderr, done.stderr
    share = tmp_path / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "flexrobot").is_file()
    assert (share / "flexrobot" / "package.xml").is_file() and (share / "flexrobot" / "config" / "robot.yaml").is_file()
