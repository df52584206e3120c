"""What every flexrobot node shares: QoS, clean shutdown on SIGINT/SIGTERM, draining the queues,
the run-info and stress-message checks. rclpy is imported inside the functions that need it so
the checks stay testable without ROS."""

import math
import signal
import time

import numpy as np

from flexrobot_fatigue import cdr, topics
from flexrobot_fatigue.errors import UserError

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


def init(args=None):
    """rclpy.init without rclpy's signal handlers: the nodes own SIGINT/SIGTERM (StopFlag)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    use_fastdds_profile()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)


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
    Exit code 0; 2 after a UserError (logged); 1 after one of `failures` (logged as
    '<failure_prefix>: <error>'); a second Ctrl-C (KeyboardInterrupt) ends quietly with 0."""
    import rclpy

    init(args)
    stop = StopFlag()
    node = rclpy.create_node(name)
    executor = make_executor(node)
    code = 0
    try:
        body(node, executor, stop)
    except UserError as exc:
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
    wait = parse_wait_spec(string_array_param(
        node, "wait_for_subscribers", [], "start when these topics have subscribers: '<topic>=<count>'"))
    wait_timeout_s = float(param(node, "wait_timeout_s", 30.0, "give up waiting for subscribers after, s"))
    ack_timeout_s = float(param(node, "ack_timeout_s", 30.0, "at the end, wait this long for acknowledgements"))
    return wait, wait_timeout_s, ack_timeout_s


def analysis_params(node) -> dict:
    """The fatigue-analysis parameters of the fatigue node and the lifetime monitor, as keyword
    arguments (material, angles_deg, haigh, miner, materials_path) of their cores."""
    from rclpy.parameter import Parameter

    material = param(node, "material", "", "material for every point ('' = from the run info)")
    angles = node.declare_parameter("angles_deg", Parameter.Type.DOUBLE_ARRAY).value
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


def param(node, name: str, default, description: str = ""):
    """Declare a parameter with a default and a description, return its value."""
    from rcl_interfaces.msg import ParameterDescriptor

    return node.declare_parameter(name, default, ParameterDescriptor(description=description)).value


def string_array_param(node, name: str, default: list[str], description: str = "") -> list[str]:
    """A string-array parameter; an empty default declares the type only (value [] unless set).
    Empty strings are dropped, so YAML files can write [""] for "none" (rcl cannot type [])."""
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.parameter import Parameter

    desc = ParameterDescriptor(description=description)
    if default:
        value = node.declare_parameter(name, [str(v) for v in default], desc).value
    else:
        value = node.declare_parameter(name, Parameter.Type.STRING_ARRAY, desc).value
    return [str(v) for v in (value or []) if str(v) != ""]


def parse_wait_spec(entries) -> dict[str, int]:
    """'topic=count' entries -> {topic: count}; ValueError naming a bad entry."""
    out = {}
    for e in entries:
        topic, sep, count = str(e).rpartition("=")
        if not sep or not topic or not count.strip().isdigit():
            raise ValueError(f"bad wait_for_subscribers entry {e!r} (expected '<topic>=<count>')")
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
        raise ValueError(f"wait_for_subscribers names topics this node does not publish: {unknown}")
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
    other than the known ones, a value count per sample other than the channel count, non-finite
    values, times not increasing. The first accepted message (or set_points) fixes the point
    list; later messages may order the channels differently.
    """

    def __init__(self, points=None):
        self.points: list[str] | None = list(points) if points else None
        # names of accepted messages -> their sigma and tau columns in self.points order: a
        # stream repeats its names, so their checks run once
        self._columns: dict[tuple[str, ...], tuple[list[int], list[int]]] = {}

    def set_points(self, points) -> None:
        self.points = list(points)
        self._columns.clear()

    def check(self, msg: cdr.Trajectory, last_t_ns: int | None = None) -> StressBatch:
        """StressBatch of a decoded message or ValueError naming what is wrong (in the order
        the checks are listed above, names first)."""
        names = msg.joint_names
        key = tuple(names)
        columns = self._columns.get(key)
        if columns is None:
            points, s_idx, t_idx = topics.split_stress_channels(names)   # ValueError: unknown channel
            if len(set(names)) != len(names):
                raise ValueError("stress message repeats a channel name")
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
    messages that arrive before core.ready (point materials unknown) wait, up to
    run_info_timeout_s (then the default material is used); the others go to
    core.feed_message, whose ValueError/UserError rejects a message (counted in core.rejected,
    logged, damage untouched); fed() runs after each accepted one. After `closing` is set,
    arriving messages are ignored."""

    def __init__(self, core, log, work: WorkCounter, run_info_timeout_s: float, fed):
        self.core, self.log, self.work, self.fed = core, log, work, fed
        self.run_info_timeout_s = float(run_info_timeout_s)
        self.waiting: list = []                     # raw stress messages before the materials are known
        self.waiting_since = None
        self.closing = False

    def on_stress(self, data) -> None:
        if self.closing:
            return
        self.work.tick()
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
        """A RUN_INFO message: its point materials go to the core; the parsed info, or None
        (after a warning) when it is not a run description. The caller then flush()es."""
        self.work.tick()
        try:
            info = parse_run_info(msg.data)
        except ValueError as exc:
            self.log.warning(f"ignoring run info: {exc}")
            return None
        self.core.point_materials = {str(k): str(v) for k, v in info[topics.META_POINTS].items()}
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
    return info


def finite_or_inf(x: float) -> float:
    return float(x) if math.isfinite(x) else math.inf


def level_for(consumed: float, warn: float, error: float) -> int:
    """diagnostic_msgs/DiagnosticStatus level (0 OK, 1 WARN, 2 ERROR) from a consumed fraction."""
    if not math.isfinite(consumed) or consumed >= error:
        return 2
    return 1 if consumed >= warn else 0
