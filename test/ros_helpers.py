"""Helpers for the ROS integration tests (no tests here): node processes, an in-test rclpy node on
the test's own DDS domain, MCAP read-back with both readers."""

import contextlib
import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

from flexrobot_common.environ import environ_restored

REPO = Path(__file__).resolve().parent.parent
MODULES = {
    "sim_node": "flexrobot_sim.nodes.sim_node",
    "recorder_node": "flexrobot_sim.nodes.recorder_node",
    "player_node": "flexrobot_sim.nodes.player_node",
    "fatigue_node": "flexrobot_fatigue.nodes.fatigue_node",
    "lifetime_monitor": "flexrobot_fatigue.nodes.lifetime_monitor",
}
STRESS = "/flexrobot/stress"
# a short, damaging run: the elementary Miner rule damages below the endurance limit too
SIM_PARAMS = {"real_time_factor": 0.0, "cycles": 1, "wait_timeout_s": 60.0}


class NodeProcess:
    """A node in its own process, parameters from a YAML file, output to a log file."""

    def __init__(self, name, params: dict, env: dict, workdir: Path, tag: str = ""):
        self.name = name
        tag = tag or name
        self.params_file = workdir / f"{tag}.yaml"
        self.params_file.write_text(yaml.safe_dump({name: {"ros__parameters": params}}))
        self.log_file = workdir / f"{tag}.log"
        self._log = open(self.log_file, "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", MODULES[name], "--ros-args", "--params-file", str(self.params_file)],
            env=env, stdout=self._log, stderr=subprocess.STDOUT, cwd=workdir)

    @property
    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_file.read_text()

    def wait_for_log(self, text: str, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while text not in self.log:
            assert self.proc.poll() is None or text in self.log, f"{self.name} exited:\n{self.log}"
            assert time.monotonic() < deadline, f"{self.name} never logged {text!r}:\n{self.log}"
            time.sleep(0.05)

    def stop(self, sig=signal.SIGINT, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise

    def wait(self, timeout: float = 60.0) -> int:
        rc = self.proc.wait(timeout)
        if not self._log.closed:
            self._log.close()
        return rc


@contextlib.contextmanager
def nodes_stopped(*procs):
    """Make sure no node process outlives the test."""
    try:
        yield
    finally:
        for p in procs:
            if p.proc.poll() is None:
                p.proc.kill()
                p.proc.wait(10)


@contextlib.contextmanager
def ros_node(env: dict, name: str = "test_probe"):
    """An rclpy node in the test process, on the test's domain; yields (node, executor)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    with environ_restored(("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")):
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = env["ROS_AUTOMATIC_DISCOVERY_RANGE"]
        os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
        node = rclpy.create_node(name, context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        try:
            yield node, ex
        finally:
            ex.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=ctx)


def collect(node, topic: str, type_cls, out: list, qos=None):
    """Subscribe raw (reliable, keep all) and append the received bytes to out."""
    from flexrobot_common.ros_node import stream_qos

    return node.create_subscription(type_cls, topic, out.append, qos or stream_qos(), raw=True)


def spin_until(ex, cond, timeout: float, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        ex.spin_once(timeout_sec=0.05)


def spin_seconds(ex, seconds: float) -> None:
    """Run callbacks (one spin_once at a time) for this long."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)


def mcap_messages(path):
    """(header, summary, {topic: [(log_time, bytes)]}, {name: metadata}) read with mcap."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        header = reader.get_header()
        msgs: dict[str, list] = {}
        for _s, ch, m in reader.iter_messages(log_time_order=False):
            msgs.setdefault(ch.topic, []).append((m.log_time, bytes(m.data)))
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return header, summary, msgs, meta


def decode_everything(path) -> int:
    """Decode every message with mcap-ros2-support and with rosbags; returns the count."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    with open(path, "rb") as f:
        n_mcap = sum(1 for _ in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    store = get_typestore(Stores.EMPTY)
    n_rb = 0
    with Reader(Path(path)) as rd:
        for c in rd.connections:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        for c, _t, raw in rd.messages():
            store.deserialize_cdr(raw, c.msgtype)
            n_rb += 1
    assert n_mcap == n_rb
    return n_rb


def fatigue_values(data: bytes) -> dict[str, dict[str, float]]:
    """FATIGUE message -> {point: {suffix: value}}."""
    from flexrobot_common import cdr

    msg = cdr.decode_trajectory(data)
    out: dict[str, dict[str, float]] = {}
    for name, v in zip(msg.joint_names, msg.positions[0], strict=True):
        point, _, suffix = name.rpartition(".")
        out.setdefault(point, {})[suffix] = float(v)
    return out


_domain_counter = itertools.count()


def next_domain_id() -> int:
    """A DDS domain for the next ROS test, 1..100 (below the ephemeral ports): each pytest-xdist
    worker takes its own slice, so parallel workers never share a graph; within a slice the ids
    cycle (tests of one worker run one after the other). A run without xdist uses 1..100, offset
    by its pid so that two pytest sessions on one machine rarely meet."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    n_workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
    if worker.startswith("gw"):
        width = 100 // n_workers
        return 1 + int(worker[2:]) * width + next(_domain_counter) % width
    return 1 + (os.getpid() * 7 + next(_domain_counter)) % 100


def isolated_env() -> dict:
    """Environment for ROS processes of one test or module: its own DDS domain (next_domain_id),
    discovery on localhost only, Fast DDS, unbuffered output."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(next_domain_id())
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def sim_wait(stress: int, task_cycle: int, recorder: bool) -> list[str]:
    from flexrobot_common import topics

    spec = [f"{topics.STRESS}={stress}", f"{topics.TASK_CYCLE}={task_cycle}"]
    if recorder:
        spec += [f"{t}=1" for t in topics.SIM_TOPICS if t not in (topics.STRESS, topics.TASK_CYCLE)]
    return spec


def launch_and_interrupt(launch_args: list[str], env: dict, *, cwd=None, preexec_fn=None) -> tuple[int, str]:
    """`flexrobot launch ARGS` until its sim node reports "simulating", 1 s more, then SIGINT (what
    Ctrl-C sends); (exit code, everything it printed). A launch still running after 90 s gets
    SIGTERM (it then stops its nodes too), then is killed."""
    import signal
    import subprocess
    import sys
    import time

    launch = subprocess.Popen([sys.executable, "-m", "flexrobot_sim.cli", "launch", *launch_args], env=env,
                              cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              preexec_fn=preexec_fn)
    lines, rest = [], ""
    try:
        for line in launch.stdout:
            lines.append(line)
            if "[sim_node]" in line and "simulating" in line:
                break
        time.sleep(1.0)
        launch.send_signal(signal.SIGINT)
        rest, _ = launch.communicate(timeout=90)
    finally:
        if launch.poll() is None:
            launch.send_signal(signal.SIGTERM)
            try:
                launch.wait(60)
            except subprocess.TimeoutExpired:
                launch.kill()
    return launch.returncode, "".join(lines) + rest
