"""`flexrobot launch [--params FILE] [--record [OUT.mcap]]`: the ROS graph without ros2 launch.

Starts fatigue_node, lifetime_monitor (and recorder_node with --record), then sim_node, each a
separate process with the same parameter file; sim_node waits until the consumers are matched
on its topics, so nothing is published before they listen. Their logs are forwarded line by
line, prefixed with the node name. When the sim finishes (or on Ctrl-C / SIGTERM) the processes
are stopped in order with SIGINT: the sim first, then the consumers, which drain what they
already received and close (the recorder writes a valid indexed file). A process that does not
stop in time gets SIGTERM, then SIGKILL. Exit code: 0 when every node ended cleanly.
Outputs the parameter file leaves open go to the user data directory (default_outputs), never
into the current directory.
"""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from flexrobot_common import topics
from flexrobot_common.errors import UserError
from flexrobot_common.paths import config_file, default_recording, user_data_dir
from flexrobot_common.yaml_file import read_yaml

NODES = {
    "fatigue_node": "flexrobot_fatigue.nodes.fatigue_node",
    "lifetime_monitor": "flexrobot_fatigue.nodes.lifetime_monitor",
    "recorder_node": "flexrobot_sim.nodes.recorder_node",
    "sim_node": "flexrobot_sim.nodes.sim_node",
}
STOP_TIMEOUT_S = 20.0


def register(subparsers):
    p = subparsers.add_parser(
        "launch", help="run the ROS graph: sim, fatigue and lifetime monitor (and a recorder)",
        description="Start sim_node, fatigue_node and lifetime_monitor (and recorder_node with --record) as "
                    "separate processes, forward their logs, and stop them all cleanly when the sim finishes "
                    "or on Ctrl-C.")
    p.add_argument("--params", metavar="FILE", help="ROS parameter YAML for all nodes (default: config/nodes.yaml)")
    p.add_argument("--record", metavar="OUT.mcap", nargs="?", const="",
                   help="also record the sim topics into this MCAP file (no name: flexrobot_<date>_<time>.mcap "
                        "in the user data directory, $FLEXROBOT_DATA_DIR)")
    p.set_defaults(func=run)
    return p


def _params_file(path: str | None) -> tuple[Path, dict]:
    """The parameter file (given or the shipped config/nodes.yaml) and its content, checked as
    the nodes check it (ros_node.check_params_file: regular, bounded, valid YAML, a mapping)."""
    p = Path(path) if path else config_file("nodes.yaml")
    doc = read_yaml(p, "parameter")
    if not isinstance(doc, dict):
        raise UserError(f"parameter file {str(p)!r} must map node names to ros__parameters")
    return p, doc


def node_param_given(doc: dict, node: str, name: str) -> bool:
    """True when the parameter file sets `name` for `node` (by its name, /name or /**)."""
    for key in (node, f"/{node}", "/**"):
        section = doc.get(key)
        params = section.get("ros__parameters") if isinstance(section, dict) else None
        if isinstance(params, dict) and name in params:
            return True
    return False


def default_outputs(doc: dict, record: str | None) -> tuple[list[str], str | None]:
    """Launch's choice of the outputs the parameter file leaves open, never in the current
    directory: the monitor's state file (user_data_dir()/lifetime_state.json, one service life
    across launches) and, for --record without a name, the recorder's file. Returns (the extra
    lifetime_monitor arguments, the recording path or None)."""
    monitor = []
    if not node_param_given(doc, "lifetime_monitor", "state_file"):
        monitor = ["-p", f"state_file:={user_data_dir() / 'lifetime_state.json'}"]
    if record == "":
        record = str(default_recording())
    return monitor, record


def sim_wait_spec(record: bool) -> list[str]:
    """What sim_node waits for: the stress consumers (fatigue, monitor, recorder), the task-cycle
    consumers (fatigue, recorder) and, when recording, one subscriber on every other topic."""
    n_stress = 2 + record
    spec = [f"{topics.STRESS}={n_stress}", f"{topics.TASK_CYCLE}={1 + record}"]
    if record:
        spec += [f"{t}=1" for t in topics.SIM_TOPICS if t not in (topics.STRESS, topics.TASK_CYCLE)]
    return spec


class Graph:
    def __init__(self, params: Path, record: str | None):
        self.params = params
        self.record = record
        self.procs: dict[str, subprocess.Popen] = {}
        self.threads: list[threading.Thread] = []
        self.lock = threading.Lock()

    def _env(self) -> dict:
        env = dict(os.environ)
        env.update(PYTHONUNBUFFERED="1", RCUTILS_LOGGING_BUFFERED_STREAM="0", RCUTILS_COLORIZED_OUTPUT="0")
        return env

    def start(self, name: str, extra: list[str] = ()) -> None:
        cmd = [sys.executable, "-m", NODES[name], "--ros-args", "--params-file", str(self.params), *extra]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
                                env=self._env(), start_new_session=True)   # Ctrl-C reaches us, we stop them in order
        self.procs[name] = proc
        t = threading.Thread(target=self._forward, args=(name, proc), daemon=True)
        t.start()
        self.threads.append(t)

    def _forward(self, name: str, proc: subprocess.Popen) -> None:
        for line in proc.stdout:
            with self.lock:
                print(f"[{name}] {line.rstrip()}", flush=True)

    def say(self, text: str) -> None:
        with self.lock:
            print(f"[launch] {text}", flush=True)

    def stop(self, names) -> None:
        """SIGINT, then SIGTERM, then SIGKILL, waiting STOP_TIMEOUT_S for each step."""
        live = [n for n in names if n in self.procs and self.procs[n].poll() is None]
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if not live:
                return
            for n in live:
                try:
                    self.procs[n].send_signal(sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + (STOP_TIMEOUT_S if sig != signal.SIGKILL else 5.0)
            while live and time.monotonic() < deadline:
                live = [n for n in live if self.procs[n].poll() is None]
                time.sleep(0.05)
            if live and sig != signal.SIGKILL:
                self.say(f"{', '.join(live)} did not stop on {signal.Signals(sig).name}")

    def finish(self) -> None:
        for t in self.threads:
            t.join(timeout=2.0)


def run(args) -> int:
    params, doc = _params_file(args.params)
    monitor_args, record = default_outputs(doc, args.record)
    if record:
        out = Path(record)
        if out.parent and not out.parent.exists():
            raise UserError(f"directory of --record {record!r} does not exist")
        if out.exists() and out.resolve() == params.resolve():
            raise UserError(f"--record {record!r} is the parameter file: an output never replaces an input")
    graph = Graph(params, record)
    stop = {"sig": None}

    def on_signal(signum, _frame):
        stop["sig"] = signal.Signals(signum).name

    # Both explicitly: a shell's `&` starts us with SIGINT ignored (no KeyboardInterrupt then).
    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    consumers = ["fatigue_node", "lifetime_monitor"] + (["recorder_node"] if record else [])
    extra = {"lifetime_monitor": monitor_args,
             "recorder_node": ["-p", f"output:={Path(record).resolve()}"] if record else []}
    try:
        for name in consumers:
            graph.start(name, extra.get(name, []))
        spec = ", ".join(f"'{s}'" for s in sim_wait_spec(bool(record)))
        graph.start("sim_node", ["-p", f"wait_for_subscribers:=[{spec}]"])
        graph.say(f"started {', '.join(graph.procs)} (parameters {params})")
        if monitor_args:
            graph.say(f"lifetime state: {monitor_args[1].split(':=', 1)[1]}")
        if record:
            graph.say(f"recording to {Path(record).resolve()}")
        while stop["sig"] is None:
            sim = graph.procs["sim_node"].poll()
            if sim is not None:
                graph.say(f"sim_node finished (exit {sim}); stopping the others")
                break
            dead = [n for n in consumers if graph.procs[n].poll() is not None]
            if dead:
                graph.say(f"{', '.join(dead)} exited unexpectedly; stopping the graph")
                break
            time.sleep(0.1)
        else:
            graph.say(f"{'Ctrl-C' if stop['sig'] == 'SIGINT' else stop['sig']}: stopping the graph")
        graph.stop(["sim_node"])
        graph.stop(consumers)
    finally:
        graph.stop(list(graph.procs))
        graph.finish()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    codes = {n: p.returncode for n, p in graph.procs.items()}
    bad = {n: c for n, c in codes.items() if c not in (0, None)}
    if bad:
        graph.say(f"nodes ended with errors: {bad}")
        return 1
    return 0
