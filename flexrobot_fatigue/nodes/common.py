"""What every flexrobot node shares: QoS, clean shutdown on SIGINT/SIGTERM, draining the queues,
the run-info and stress-message checks. rclpy is imported inside the functions that need it so
the checks stay testable without ROS."""

import math
import signal
import time

import numpy as np

from flexrobot_common import cdr, topics
from flexrobot_common.errors import UserError

# Lossless streams: reliable + keep all on both ends; a slow reader then throttles the writer
# (FastDDS blocks publish()) instead of dropping samples.
STREAM_DEPTH = 1000


def stream_qos():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=STREAM_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def run_info_qos():
    """RUN_INFO: latched (transient local), the latest description for late joiners."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def run_info_reader_qos():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def output_qos():
    """Status outputs (fatigue, lifetime, diagnostics): reliable, last 100."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)


# FastDDS writers send their periodic heartbeat every 3 s by default, and a subscriber acknowledges
# the last samples only on a heartbeat: Publisher.wait_for_all_acked at the end of a run then
# waits ~3 s. A 50 ms period makes that wait short; used unless the user names a profile file.
_FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <publisher profile_name="flexrobot_publisher" is_default_profile="true">
    <times><heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod></times>
  </publisher>
</profiles>
"""
_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def use_fastdds_profile() -> None:
    """Point FastDDS at the flexrobot default profile (see above) when no profile file is set."""
    import hashlib
    import os
    import tempfile
    from pathlib import Path

    if any(os.environ.get(k) for k in _PROFILE_VARS):
        return
    if not os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp").startswith("rmw_fastrtps"):
        return
    digest = hashlib.sha256(_FASTDDS_PROFILE.encode()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f"flexrobot_fastdds_{digest}.xml"
    if not path.exists():
        tmp = path.with_name(f"{path.name}.{os.getpid()}")
        tmp.write_text(_FASTDDS_PROFILE)
        os.replace(tmp, path)
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(path)


def params_files(args) -> list[str]:
    """The --params-file arguments inside the --ros-args sections of a command line."""
    out, in_ros = [], False
    for i, a in enumerate(args):
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a == "--params-file" and i + 1 < len(args):
            out.append(args[i + 1])
    return out


def check_params_file(path: str) -> None:
    """A --params-file as rcl needs it (checked before rcl reads it, which has no size limit and
    reports errors as tracebacks): a regular YAML file of bounded size mapping node names to
    their parameters; UserError naming it otherwise."""
    from flexrobot_common.yaml_file import read_yaml

    doc = read_yaml(path, "parameter")
    if not isinstance(doc, dict):
        raise UserError(f"parameter file {path!r} must map node names to ros__parameters")


def _rcl_message(exc) -> str:
    """rcl's error text without its source locations (', at /project/src/...:123')."""
    import re

    return re.sub(r",? at /\S+:\d+", "", str(exc)).replace("failed to initialize rcl: ", "").strip()


def init(args=None):
    """rclpy.init without rclpy's signal handlers: the nodes own SIGINT/SIGTERM (StopFlag).
    The --params-file arguments are checked first (check_params_file); any other argument rcl
    refuses is a UserError too."""
    import sys

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    for path in params_files(list(sys.argv if args is None else args)):
        check_params_file(path)
    use_fastdds_profile()
    with _StderrHeld() as held:
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        except RuntimeError as exc:        # (rclpy's RCLError): a malformed -p, --remap, ...
            held.drop = True               # (rcl's own "Failed to parse global arguments" line)
            raise UserError(f"bad ROS arguments: {_rcl_message(exc)}") from None


class _StderrHeld:
    """Holds what C code writes to file descriptor 2 meanwhile and writes it out at the end,
    unless `drop` was set: rcl logs a second, vaguer line for an argument rclpy then reports."""

    def __enter__(self):
        import os
        import tempfile

        self.drop = False
        self._tmp = tempfile.TemporaryFile()
        self._saved = os.dup(2)
        os.dup2(self._tmp.fileno(), 2)
        return self

    def __exit__(self, *exc):
        import os

        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._tmp.seek(0)
        text = self._tmp.read()
        self._tmp.close()
        if text and not self.drop:
            os.write(2, text)
        return False


def make_executor(node, *, events: bool = True):
    """The executor a node spins: rclpy's EventsExecutor (C++ event queue, about 2-3x less
    overhead per message than SingleThreadedExecutor, which rebuilds its wait set on every
    spin) unless events=False or FLEXROBOT_EXECUTOR=single. The EventsExecutor of rclpy 7.1
    fails on callbacks that take the message info, so nodes needing it pass events=False."""
    import os

    from rclpy.executors import SingleThreadedExecutor

    ex = None
    if events and os.environ.get("FLEXROBOT_EXECUTOR", "events") != "single":
        try:
            from rclpy.experimental import EventsExecutor

            ex = EventsExecutor(context=node.context)
        except ImportError:
            ex = None
    ex = ex or SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    return ex


class StopFlag:
    """Set by SIGINT or SIGTERM; the nodes poll it between spins and then close cleanly."""

    def __init__(self):
        self.requested = False
        self.signal_name = ""
        self.time_ns = 0                   # wall clock (as DDS receive timestamps) of the request
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum, _frame):
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt        # a second Ctrl-C: stop draining
        self.requested = True
        self.time_ns = time.time_ns()
        self.signal_name = signal.Signals(signum).name


class WorkCounter:
    """Counts callbacks that did work, so a loop can tell when the queues ran dry."""

    def __init__(self):
        self.n = 0

    def tick(self) -> None:
        self.n += 1


class Every:
    """A periodic job run from the node's own loop (no executor timer: the EventsExecutor of
    rclpy 7.1 can miss timer events, see ros2/rclcpp#2803); call() runs it when due."""

    def __init__(self, period_s: float, job):
        self.period_s, self.job = float(period_s), job
        self.next = time.monotonic() + self.period_s

    def __call__(self) -> None:
        now = time.monotonic()
        if now >= self.next:
            self.next = now + self.period_s
            self.job()


def is_events_executor(executor) -> bool:
    """rclpy's EventsExecutor (a C++ class under a factory function, so not isinstance-testable)."""
    return type(executor).__name__ == "EventsExecutor"


def spin_for(executor, timeout_s: float) -> None:
    """Run the callbacks that come within timeout_s. The EventsExecutor runs them all in one call
    into its C++ loop (spin_until_future_complete on a fresh future that nobody completes), which
    costs about 16 us less per message than one spin_once per callback; any other executor takes
    at most one callback."""
    from rclpy.task import Future

    if is_events_executor(executor):
        executor.spin_until_future_complete(Future(), timeout_sec=timeout_s)
    else:
        executor.spin_once(timeout_sec=timeout_s)


def spin_until(executor, done, *, timeout_s: float = 0.1, jobs=(), each=None) -> None:
    """Spin until done(), running the periodic jobs in between. With each (called after every
    callback) one callback per spin; without, the callbacks of up to timeout_s per spin (spin_for),
    so done() is seen within timeout_s."""
    timeout_s = min([timeout_s] + [j.period_s for j in jobs])
    while not done():
        if each is not None:
            executor.spin_once(timeout_sec=timeout_s)
            each()
        else:
            spin_for(executor, timeout_s)
        for job in jobs:
            job()


def drain(executor, counter: WorkCounter, *, quiet_s: float = 0.5, max_s: float = 10.0) -> None:
    """Keep executing callbacks until none ran for quiet_s (or max_s passed): what is already
    queued in the DDS readers gets processed before a node closes."""
    deadline = time.monotonic() + max_s
    last_n, last_change = counter.n, time.monotonic()
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=min(0.05, quiet_s))
        now = time.monotonic()
        if counter.n != last_n:
            last_n, last_change = counter.n, now
        elif now - last_change >= quiet_s:
            return


class StopMarker:
    """Ends a drain exactly at the stop: a message on a hidden node-local topic, published when
    the stop is handled, is queued behind every message that had arrived (the EventsExecutor
    runs events in arrival order), so once its callback ran, all of those were processed and
    later ones can be left. With another executor (no such order) the drain ends when no
    callback ran for a while."""

    def __init__(self, node):
        import os

        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Empty

        self.fired = False
        topic = f"/_flexrobot/stop_marker_{os.getpid()}"
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self._msg = Empty()
        self._pub = node.create_publisher(Empty, topic, qos)
        self._sub = node.create_subscription(Empty, topic, self._on_fired, qos)

    def _on_fired(self, _msg) -> None:
        self.fired = True

    def drain(self, executor, counter: WorkCounter, *, max_s: float = 10.0) -> None:
        deadline = time.monotonic() + max_s
        while self._pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)          # (matched at start-up, normally)
        self._pub.publish(self._msg)
        while not self.fired and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if not is_events_executor(executor):
            drain(executor, counter, quiet_s=0.3, max_s=3.0)


def wait_acked(publishers: dict, timeout_s: float = 2.0, *, log=None, stop: StopFlag | None = None) -> None:
    """Before exiting: let every subscriber acknowledge the last outputs (reliable delivery).
    publishers: {topic: publisher}. After a stop request (stop given and set) wait at most 5 s;
    with a logger, warn about each topic not acknowledged in time."""
    from rclpy.duration import Duration

    if stop is not None and stop.requested:
        timeout_s = min(timeout_s, 5.0)
    deadline = time.monotonic() + timeout_s
    for topic, pub in publishers.items():
        acked = pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
        if not acked and log is not None:
            log.warning(f"not all subscribers acknowledged {topic} within {timeout_s:g} s")


def run_node(name: str, body, args=None, *, failures: tuple = (), failure_prefix: str = "failed") -> int:
    """main() of every flexrobot node: rclpy up (common.init), a StopFlag, the node and its
    executor (make_executor), body(node, executor, stop), then executor, node and rclpy down.
    Exit code 0; 2 after a UserError or a bad ROS argument or parameter (one error line, also
    before the node exists); 1 after one of `failures` (logged as
    '<failure_prefix>: <error>'); a second Ctrl-C (KeyboardInterrupt) ends quietly with 0."""
    import rclpy
    import rclpy.logging
    from rclpy.exceptions import ParameterException

    try:
        init(args)
        stop = StopFlag()
        node = rclpy.create_node(name)
    except (UserError, ValueError, RuntimeError, ParameterException) as exc:   # (rcl: bad names, remaps)
        rclpy.logging.get_logger(name).error(str(exc))
        rclpy.try_shutdown()
        return 2
    executor = make_executor(node)
    code = 0
    try:
        body(node, executor, stop)
    except (UserError, ParameterException) as exc:     # (a parameter declared without param())
        node.get_logger().error(str(exc))
        code = 2
    except failures as exc:
        node.get_logger().error(f"{failure_prefix}: {exc}")
        code = 1
    except KeyboardInterrupt:
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return code


def serve_until_stopped(node, executor, stop: StopFlag, work: WorkCounter, *, jobs=(), each=None,
                        on_stop=None) -> None:
    """The loop of the subscribing nodes: spin (spin_until with each and jobs) until SIGINT or
    SIGTERM, call on_stop() (if given), then process exactly what had arrived by the stop
    (StopMarker.drain)."""
    marker = StopMarker(node)
    spin_until(executor, lambda: stop.requested, jobs=jobs, each=each)
    if on_stop is not None:
        on_stop()
    marker.drain(executor, work)


def delivery_params(node) -> tuple[dict[str, int], float, float]:
    """The publishing nodes' start/end parameters: (wait_for_subscribers as {topic: count},
    wait_timeout_s, ack_timeout_s)."""
    entries = string_array_param(node, "wait_for_subscribers", [],
                                 "start when these topics have subscribers: '<topic>=<count>'")
    try:
        wait = parse_wait_spec(entries)
    except ValueError as exc:
        raise UserError(f"{node.get_name()} parameter wait_for_subscribers: {exc}") from None
    wait_timeout_s = float(param(node, "wait_timeout_s", 30.0, "give up waiting for subscribers after, s"))
    ack_timeout_s = float(param(node, "ack_timeout_s", 30.0, "at the end, wait this long for acknowledgements"))
    return wait, wait_timeout_s, ack_timeout_s


def analysis_params(node) -> dict:
    """The fatigue-analysis parameters of the fatigue node and the lifetime monitor, as keyword
    arguments (material, angles_deg, haigh, miner, materials_path) of their cores."""
    material = param(node, "material", "", "material for every point ('' = from the run info)")
    angles = double_array_param(node, "angles_deg", "cutting-plane angles, deg ([] = the default set)")
    haigh = param(node, "haigh", "fkm", "Haigh diagram: fkm or goodman")
    miner = param(node, "miner", "original", "Miner rule: original, elementary or haibach")
    materials_path = param(node, "materials_file", "", "materials YAML ('' = the shipped config/materials.yaml)")
    return dict(material=material, angles_deg=angles, haigh=haigh, miner=miner, materials_path=materials_path or None)


def checked_analysis(material: str, angles_deg, haigh: str, miner: str, materials_path):
    """The analysis settings of analysis_params, checked before any data arrive (UserError naming
    a bad one): (cutting angles in degrees or None for the default set, the materials table)."""
    from flexrobot_fatigue.cutting_plane import as_angles_deg
    from flexrobot_fatigue.haigh import haigh_code
    from flexrobot_fatigue.material import load_materials
    from flexrobot_fatigue.woehler import miner_code

    haigh_code(haigh)
    miner_code(miner)
    angles = None if angles_deg is None or len(angles_deg) == 0 else as_angles_deg(angles_deg)
    materials = load_materials(materials_path)
    if material and material not in materials:
        raise UserError(f"unknown material {material!r} (known: {', '.join(sorted(materials))})")
    return angles, materials


def load_kernels(materials: dict) -> None:
    """The analysing nodes' start-up: the accumulator kernels ready before the first message."""
    from flexrobot_fatigue.accumulator import load_kernels as load
    from flexrobot_fatigue.material import DEFAULT_MATERIAL

    load(materials.get(DEFAULT_MATERIAL) or next(iter(materials.values())))


# --- parameters -------------------------------------------------------------------------------

# The allowed values of every node parameter that has a limit, by name (one meaning per name in
# all nodes): ("min", x) value >= x, ("above", x) value > x, ("choices", (...)). param() checks
# them (keyword arguments of param() take precedence), so a node cannot start with a value its
# code would misread. Floats must also be finite.
PARAM_LIMITS = {
    # sim_node
    "rate_hz": ("above", 0.0), "real_time_factor": ("min", 0.0), "cycles": ("min", 0),
    "batch_size": ("min", 1), "chunk_s": ("above", 0.0),
    # publishing nodes (delivery_params)
    "wait_timeout_s": ("min", 0.0), "ack_timeout_s": ("min", 0.0),
    # recorder_node
    "chunk_size": ("min", 1), "flush_interval_s": ("min", 0.0),
    # player_node
    "rate": ("min", 0.0), "clock_period_s": ("above", 0.0),
    # fatigue_node, lifetime_monitor
    "publish_rate_hz": ("min", 0.0), "warn_consumed": ("min", 0.0), "error_consumed": ("above", 0.0),
    "design_life_s": ("min", 0.0), "run_info_timeout_s": ("min", 0.0), "feed_block_samples": ("min", 1),
    "max_update_s": ("above", 0.0),
}   # (names checked where they are used: log_time in recorder_node, compression in bag.Ros2McapWriter,
    # haigh/miner/material in checked_analysis)

_KINDS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _kind(value) -> str:
    return _KINDS.get(type(value), type(value).__name__)


def _limit_text(limit) -> str:
    if limit is None:
        return ""
    how, x = limit
    if how == "choices":
        return f" ({' or '.join(repr(c) for c in x)})"
    return f" {'>=' if how == 'min' else '>'} {x:g}"


def checked_param_value(node_name: str, name: str, value, default, limit=None, note: str = ""):
    """A parameter value checked against the type of its default and its limit (see
    PARAM_LIMITS); an integer is accepted for a float parameter. UserError naming the parameter,
    the value and what is allowed otherwise."""
    want = type(default)
    if want is float and type(value) is int:
        value = float(value)
    allowed = f"{_KINDS.get(want, want.__name__)}{_limit_text(limit)}{f' ({note})' if note else ''}"
    ok = type(value) is want
    if ok and want is float and not math.isfinite(value):
        ok = False
    if ok and limit is not None:
        how, x = limit
        ok = value in x if how == "choices" else (value >= x if how == "min" else value > x)
    if not ok:
        what = "is out of range" if type(value) is want else f"({_kind(value)}) has the wrong type"
        raise UserError(f"{node_name} parameter {name} = {value!r} {what}: must be {allowed}")
    return value


def _override(node, name: str):
    """The value given for `name` on the command line or in a --params-file, or None."""
    given = getattr(node, "_parameter_overrides", {}).get(name)    # (rclpy keeps no public accessor)
    return None if given is None else given.value


def param(node, name: str, default, description: str = "", *, minimum=None, above=None, choices=None,
          note: str = ""):
    """Declare a parameter with a default and a description, return its value, checked
    (checked_param_value) against minimum / above / choices if given, else PARAM_LIMITS[name]:
    a wrong type (e.g. cycles:=abc) or a value out of range is a UserError, never rclpy's
    InvalidParameterTypeException."""
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.exceptions import InvalidParameterTypeException

    if minimum is not None:
        limit = ("min", minimum)
    elif above is not None:
        limit = ("above", above)
    elif choices is not None:
        limit = ("choices", tuple(choices))
    else:
        limit = PARAM_LIMITS.get(name)
    given = _override(node, name)
    value = default if given is None else given
    value = checked_param_value(node.get_name(), name, value, default, limit, note)
    try:
        return node.declare_parameter(name, value, ParameterDescriptor(description=description),
                                      ignore_override=True).value
    except InvalidParameterTypeException as exc:
        raise UserError(f"{node.get_name()} parameter {name}: {exc}") from None


def _array_param(node, name: str, ptype, convert, what: str, description: str):
    """An array parameter of type ptype declared without a default (value [] unless set); the
    given value converted item by item (convert), UserError naming a wrong one."""
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.exceptions import InvalidParameterTypeException
    given = _override(node, name)
    desc = ParameterDescriptor(description=description)
    if given is None:
        return list(node.declare_parameter(name, ptype, desc).value or [])
    items = given if isinstance(given, (list, tuple)) or hasattr(given, "tolist") else None
    try:
        if items is None:
            raise TypeError
        values = [convert(v) for v in list(items)]
    except (TypeError, ValueError):
        raise UserError(f"{node.get_name()} parameter {name} = {given!r} has the wrong type: must be {what}") from None
    try:
        declared = node.declare_parameter(name, values if values else ptype, desc, ignore_override=True)
        return list(declared.value or [])
    except InvalidParameterTypeException as exc:
        raise UserError(f"{node.get_name()} parameter {name}: {exc}") from None


def _as_str(v) -> str:
    if not isinstance(v, str):
        raise TypeError
    return v


def _as_float(v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise TypeError
    return float(v)


def string_array_param(node, name: str, default: list[str], description: str = "") -> list[str]:
    """A string-array parameter; an empty default declares the type only (value [] unless set).
    Empty strings are dropped, so YAML files can write [""] for "none" (rcl cannot type [])."""
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.parameter import Parameter

    if default and _override(node, name) is None:
        value = node.declare_parameter(name, [str(v) for v in default],
                                       ParameterDescriptor(description=description)).value
    else:
        value = _array_param(node, name, Parameter.Type.STRING_ARRAY, _as_str, "a list of strings", description)
    return [str(v) for v in (value or []) if str(v) != ""]


def double_array_param(node, name: str, description: str = "") -> list[float]:
    """A list-of-numbers parameter (integers accepted), [] unless set; finite values only."""
    from rclpy.parameter import Parameter

    return [float(v) for v in _array_param(node, name, Parameter.Type.DOUBLE_ARRAY, _as_float,
                                           "a list of finite numbers", description)]


def parse_wait_spec(entries) -> dict[str, int]:
    """'topic=count' entries -> {topic: count}; ValueError naming a bad entry."""
    out = {}
    for e in entries:
        topic, sep, count = str(e).rpartition("=")
        if not sep or not topic or not count.strip().isdigit():
            raise ValueError(f"bad entry {e!r} (expected '<topic>=<count>')")
        out[topic.strip()] = int(count)
    return out


def wait_for_subscribers(node, executor, publishers: dict, wanted: dict[str, int], timeout_s: float,
                         stop: StopFlag) -> bool:
    """Spin until each wanted topic's publisher has the wanted number of matched subscriptions;
    False (after a warning) on timeout."""
    if not wanted:
        return True
    unknown = [t for t in wanted if t not in publishers]
    if unknown:
        raise UserError(f"{node.get_name()} parameter wait_for_subscribers names topics it does not publish: "
                        f"{unknown} (it publishes {sorted(publishers)})")
    deadline = time.monotonic() + timeout_s
    while not stop.requested:
        missing = {t: (publishers[t].get_subscription_count(), n) for t, n in wanted.items()
                   if publishers[t].get_subscription_count() < n}
        if not missing:
            return True
        if time.monotonic() > deadline:
            node.get_logger().warning(f"starting without all subscribers (have, wanted): {missing}")
            return False
        executor.spin_once(timeout_sec=0.05)
    return False


# --- stress messages -------------------------------------------------------------------------

class StressBatch:
    """One accepted stress message: points in the accumulator order, t (n,), sigma/tau (n, p)."""

    __slots__ = ("points", "t_ns", "sigma_pa", "tau_pa")

    def __init__(self, points, t_ns, sigma_pa, tau_pa):
        self.points, self.t_ns, self.sigma_pa, self.tau_pa = points, t_ns, sigma_pa, tau_pa

    @property
    def t_s(self) -> np.ndarray:
        return self.t_ns / 1e9


def decode_stress(data) -> cdr.Trajectory:
    """A raw STRESS message, decoded; ValueError('undecodable stress message: ...') if it is not."""
    try:
        return cdr.decode_trajectory(data)
    except ValueError as exc:                      # (UnicodeDecodeError included)
        raise ValueError(f"undecodable stress message: {exc}") from None


class StressChecker:
    """Validates decoded STRESS messages (topics.py layout, decode_stress) before they may touch
    any damage state.

    Rejects, with a reason: channel names that are not <point>.sigma/<point>.tau pairs, points
    other than the known ones, a run id (header.frame_id, when not empty) other than the
    current run's, a value count per sample other than the channel count, non-finite values,
    times not increasing (within the message and after the run's last sample). set_points (from
    the run info) fixes the point list; with adopt_points the first accepted message may fix it
    instead, without, a message before set_points is rejected (the lifetime monitor: one stray
    message must not decide which points a service life has). Later messages may order the
    channels differently.
    """

    def __init__(self, points=None, *, adopt_points: bool = True):
        self.points: list[str] | None = list(points) if points else None
        self.adopt_points = adopt_points
        # names of accepted messages -> their sigma and tau columns in self.points order: a
        # stream repeats its names, so their checks run once
        self._columns: dict[tuple[str, ...], tuple[list[int], list[int]]] = {}

    def set_points(self, points) -> None:
        self.points = list(points) if points else None
        self._columns.clear()

    def check(self, msg: cdr.Trajectory, last_t_ns: int | None = None, run_id: str | None = None) -> StressBatch:
        """StressBatch of a decoded message or ValueError naming what is wrong (in the order
        the checks are listed above, names first). run_id: the current run's id (None: any)."""
        names = msg.joint_names
        key = tuple(names)
        columns = self._columns.get(key)
        if columns is None:
            points, s_idx, t_idx = topics.split_stress_channels(names)   # ValueError: unknown channel
            if len(set(names)) != len(names):
                raise ValueError("stress message repeats a channel name")
            if self.points is None and not self.adopt_points:
                raise ValueError(f"stress message before any run info: its points {points} are not known "
                                 f"stress points of this service life")
        if msg.frame_id and run_id is not None and msg.frame_id != run_id:
            raise ValueError(f"stress message of run {msg.frame_id!r}, not of the current run {run_id or '(no id)'!r}")
        n = msg.offsets_ns.size
        if n == 0:
            raise ValueError("stress message without samples")
        if msg.positions.shape != (n, len(names)):
            raise ValueError(f"stress samples carry {msg.positions.shape[1]} values for {len(names)} channels")
        if not np.isfinite(msg.positions).all():
            bad = np.argwhere(~np.isfinite(msg.positions))[0]
            raise ValueError(f"non-finite stress {msg.positions[bad[0], bad[1]]} in channel {names[bad[1]]!r} "
                             f"at sample {bad[0]}")
        t_ns = msg.t_ns
        if n > 1 and (t_ns[1:] <= t_ns[:-1]).any():
            raise ValueError("stress sample times are not increasing within the message")
        if last_t_ns is not None and t_ns[0] <= last_t_ns:
            raise ValueError(f"stress message starts at t = {t_ns[0] / 1e9!r} s, not after the last sample "
                             f"(t = {last_t_ns / 1e9!r} s)")
        if columns is None:
            columns = self._known_columns(points, s_idx, t_idx)
            if len(self._columns) >= 64:               # (bounded, whatever the publishers send)
                self._columns.clear()
            self._columns[key] = columns
        s_cols, t_cols = columns
        return StressBatch(self.points, t_ns, msg.positions.take(s_cols, axis=1), msg.positions.take(t_cols, axis=1))

    def _known_columns(self, points, s_idx, t_idx) -> tuple[list[int], list[int]]:
        """The sigma and tau columns in self.points order (the first message fixes it);
        ValueError when the message's points are others."""
        if self.points is None:
            self.points = points
        elif set(points) != set(self.points):
            extra = sorted(set(points) - set(self.points))
            missing = sorted(set(self.points) - set(points))
            raise ValueError(f"stress channels do not match the known points (unknown: {extra}, missing: {missing})")
        order = [points.index(p) for p in self.points]
        return [s_idx[i] for i in order], [t_idx[i] for i in order]


class StressInput:
    """The stress input of the analysing nodes (fatigue node, lifetime monitor): raw STRESS
    messages that arrive before core.ready (no run info yet) wait, up to run_info_timeout_s
    (then the default material is used); the others go to core.feed_message, whose
    ValueError/UserError rejects a message (counted in core.rejected, logged, damage untouched);
    fed() runs after each accepted one. After `closing` is set, arriving messages are ignored.

    The run protocol (README, topic contract): a run starts only with a RUN_INFO message
    (take_run_info calls core.start_run), never because a stamp went back; the core's
    feed_message rejects messages of another run id and stamps not after the run's last sample.
    The core has: ready, accs, run_id (None = no run announced), point_materials, rejected,
    start_run(run_id, points), feed_message(data)."""

    def __init__(self, core, log, work: WorkCounter, run_info_timeout_s: float, fed):
        self.core, self.log, self.work, self.fed = core, log, work, fed
        self.run_info_timeout_s = float(run_info_timeout_s)
        self.waiting: list = []                     # raw stress messages before the materials are known
        self.waiting_since = None
        self.closing = False
        self.received = 0                           # stress messages that arrived
        self.run_infos = 0                          # run descriptions that arrived

    def on_stress(self, data) -> None:
        if self.closing:
            return
        self.work.tick()
        self.received += 1
        if not self.core.ready:
            self.waiting.append(data)
            self.waiting_since = self.waiting_since or time.monotonic()
            return
        self.feed(data)

    def feed(self, data) -> None:
        try:
            self.core.feed_message(data)
        except (ValueError, UserError) as exc:
            self.core.rejected += 1
            self.log.warning(f"rejected stress message ({exc}); damage unchanged")
            return
        self.fed()

    def flush(self) -> None:
        """Feed the waiting messages (call once the materials are known)."""
        waiting, self.waiting, self.waiting_since = self.waiting, [], None
        for data in waiting:
            self.feed(data)

    def take_run_info(self, msg) -> dict | None:
        """A RUN_INFO message: a start description (final false) always starts a new run, even
        with the current id (a file replayed twice is two runs); an end description (final
        true) closes the current run when its id is the current one (or the current run has
        none yet: it gets this id), else it starts a run too. The parsed info with
        info["new_run"], or None (after a warning) when it is not a run description. The caller
        then flush()es."""
        self.work.tick()
        try:
            info = parse_run_info(msg.data)
        except ValueError as exc:
            self.log.warning(f"ignoring run info: {exc}")
            return None
        self.run_infos += 1
        run_id, core = info["run_id"], self.core
        current = core.run_id
        new = not info.get("final") or (current is None and not core.accs) or (current is not None and run_id != current)
        before = core.point_materials
        if new or before is None:
            core.point_materials = {str(k): str(v) for k, v in info[topics.META_POINTS].items()}
        if new:
            points = info.get("stress_points") or list(info[topics.META_POINTS])
            try:
                core.start_run(run_id, points)
            except UserError as exc:                 # (e.g. a material this node does not know)
                core.point_materials = before
                self.log.warning(f"ignoring run info: {exc}")
                return None
            self.log.info(f"run {run_id or '(no id)'} started: {len(points)} stress points")
        elif current is None:
            core.run_id = run_id
        info["new_run"] = new
        return info

    def check_timeout(self) -> None:
        """From the periodic job: no run info after run_info_timeout_s: use the default material."""
        if self.waiting and time.monotonic() - self.waiting_since > self.run_info_timeout_s:
            self.log.warning(f"no run info after {self.run_info_timeout_s:g} s: using the default material")
            self.core.point_materials = {}
            self.flush()


# --- run info ---------------------------------------------------------------------------------

def parse_run_info(text: str) -> dict:
    """RUN_INFO JSON -> dict (ValueError when it is not a flexrobot run description)."""
    import json

    try:
        info = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"run info is not JSON: {exc}") from None
    if not isinstance(info, dict) or not isinstance(info.get(topics.META_POINTS), dict):
        raise ValueError("run info lacks the point materials")
    run_id = info.get("run_id", "")             # ("" in recordings made before run ids)
    if not isinstance(run_id, str):
        raise ValueError(f"run info has a run_id that is not a string: {run_id!r}")
    points = info.get("stress_points")
    if points is not None and (not isinstance(points, list) or not all(isinstance(x, str) for x in points)):
        raise ValueError("run info has stress_points that are not a list of names")
    info["run_id"] = run_id
    return info


def finite_or_inf(x: float) -> float:
    return float(x) if math.isfinite(x) else math.inf


def level_for(consumed: float, warn: float, error: float) -> int:
    """diagnostic_msgs/DiagnosticStatus level (0 OK, 1 WARN, 2 ERROR) from a consumed fraction."""
    if not math.isfinite(consumed) or consumed >= error:
        return 2
    return 1 if consumed >= warn else 0
