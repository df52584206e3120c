"""The package in a ROS workspace: `colcon build` of a copy of this repository, then each node
started the way `ros2 run flexrobot <exe>` starts it (ros2cli is not among the Jazzy wheels, so
its lookup is done here as ros2run.api does it: the package prefix from the ament index, the
executable under <prefix>/lib/flexrobot, run directly through its shebang)."""

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO, VENV_BIN

EXECUTABLES = ["fatigue_node", "flexrobot", "lifetime_monitor", "player_node", "recorder_node", "sim_node"]

# ros2run.api.get_executable_paths + get_executable_path, after sourcing the workspace
LOOKUP = """
import os, sys
from ament_index_python.packages import get_package_prefix, get_package_share_directory
base = os.path.join(get_package_prefix("flexrobot"), "lib", "flexrobot")
found = sorted(f for f in os.listdir(base) if os.access(os.path.join(base, f), os.X_OK))
print(base)
print(" ".join(found))
print(get_package_share_directory("flexrobot"))
"""


def _copy_sources(dest):
    """The repository's files as a clean clone has them (tracked plus new, not ignored)."""
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
                            cwd=REPO, capture_output=True, check=True).stdout.decode().split("\0")
    for rel in filter(None, listed):
        src = REPO / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def _sourced(ws, command, env):
    """Run `command` in bash after `. install/setup.sh` of the workspace."""
    return subprocess.run(["bash", "-c", f". install/setup.sh && {command}"], cwd=ws, env=env,
                          capture_output=True, text=True, timeout=180)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp("ws")
    _copy_sources(ws / "src" / "flexrobot")
    env = dict(os.environ)
    env.pop("AMENT_PREFIX_PATH", None)
    build = subprocess.run([str(VENV_BIN / "colcon"), "build", "--base-paths", "src"], cwd=ws, env=env,
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    return ws


def test_colcon_build_installs_the_executables_the_index_and_the_config(workspace):
    out = _sourced(workspace, f"{sys.executable} -c '{LOOKUP}'", dict(os.environ))
    assert out.returncode == 0, out.stderr
    base, names, share = out.stdout.split("\n")[:3]
    assert base == str(workspace / "install" / "flexrobot" / "lib" / "flexrobot")
    assert names.split() == EXECUTABLES
    assert share == str(workspace / "install" / "flexrobot" / "share" / "flexrobot")
    for f in ("package.xml", "config/robot.yaml", "config/nodes.yaml", "config/materials.yaml"):
        assert (workspace / "install" / "flexrobot" / "share" / "flexrobot" / f).is_file(), f
    first_line = (workspace / "install" / "flexrobot" / "lib" / "flexrobot" / "sim_node").read_text().split("\n")[0]
    assert first_line.startswith("#!") and first_line[2:].startswith(str(VENV_BIN))


def test_the_workspace_code_is_what_runs(workspace):
    out = _sourced(workspace, f"{sys.executable} -c 'import flexrobot_sim; print(flexrobot_sim.__file__)'",
                   dict(os.environ))
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().startswith(str(workspace / "install")), out.stdout


def _ros2_run(workspace, executable: str, ros_args: str, env, **popen):
    """Start <prefix>/lib/flexrobot/<executable> --ros-args <ros_args> in the sourced workspace."""
    exe = workspace / "install" / "flexrobot" / "lib" / "flexrobot" / executable
    env = {k: v for k, v in env.items() if k != "AMENT_PREFIX_PATH"}
    return subprocess.Popen(["bash", "-c", f". install/setup.sh && exec {exe} --ros-args {ros_args}"],
                            cwd=workspace, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, **popen)


# Each node started by `ros2 run`, given a bad parameter: it must come up (imports, ROS arguments,
# parameters) and refuse with its one-line error and exit code 2, before any numba compilation.
@pytest.mark.parametrize("executable, ros_args, message", [
    ("sim_node", "-p rate_hz:=-1.0", "sim_node parameter rate_hz = -1.0 is out of range"),
    ("recorder_node", "-p log_time:=bogus", "recorder parameter log_time must be 'sim' or 'receive'"),
    ("player_node", "-p bag:=/nonexistent/run.mcap", "cannot open MCAP file '/nonexistent/run.mcap'"),
    ("fatigue_node", "-p haigh:=bogus", "unknown Haigh method 'bogus'"),
    ("lifetime_monitor", "-p haigh:=bogus", "unknown Haigh method 'bogus'"),
])
def test_ros2_run_starts_each_node(workspace, ros_env, executable, ros_args, message):
    proc = _ros2_run(workspace, executable, ros_args, ros_env)
    try:
        out, _ = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 2, out
    assert message in out
    assert "Traceback" not in out


def test_ros2_run_recorder_with_the_installed_params_file(workspace, ros_env, tmp_path):
    """`ros2 run flexrobot recorder_node --ros-args --params-file <share>/config/nodes.yaml`:
    records until SIGINT, then closes a valid rosbag2 MCAP; nodes.yaml names no output, so it goes
    to the per-user data directory (FLEXROBOT_DATA_DIR here), never into the current directory."""
    from mcap.reader import make_reader

    params = workspace / "install" / "flexrobot" / "share" / "flexrobot" / "config" / "nodes.yaml"
    proc = _ros2_run(workspace, "recorder_node", f"--params-file {params}", ros_env)
    try:
        out = ""
        for line in proc.stdout:
            out += line
            if "recording" in line:
                break
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=60)
        out += rest
    finally:
        proc.kill()
    assert proc.returncode == 0, out
    assert not list(workspace.glob("*.mcap"))
    recorded = list(Path(ros_env["FLEXROBOT_DATA_DIR"]).glob("flexrobot_*.mcap"))
    assert len(recorded) == 1, out
    path = recorded[0]
    assert str(path) in out                                  # the node says where it writes
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        assert "rosbag2" in {m.name for m in reader.iter_metadata()}
