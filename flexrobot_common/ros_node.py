"""The ROS 2 runtime every flexrobot node shares: QoS profiles, rclpy start-up without rclpy's
signal handlers, the executor, clean shutdown on SIGINT/SIGTERM (StopFlag), periodic jobs
(Every), spinning and draining the queues, reliable delivery at the end, and run_node (a node's
main). Node modules import it; plain CLI commands never do (it imports rclpy)."""

import hashlib
import os
import re
import signal
import sys
import tempfile
import time
from pathlib import Path

import rclpy
import rclpy.logging
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from std_msgs.msg import Empty

try:
    from rclpy.experimental import EventsExecutor
except ImportError:                        # (an rclpy without the experimental executor)
    EventsExecutor = None

from .errors import UserError
from .paths import ensure_ament_prefix
from .yaml_file import read_yaml

# Lossless streams: reliable + keep all on both ends; a slow reader then throttles the writer
# (FastDDS blocks publish()) instead of dropping samples.
STREAM_DEPTH = 1000


def stream_qos():
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=STREAM_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def run_info_qos():
    """RUN_INFO: latched (transient local), the latest description for late joiners."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def run_info_reader_qos():
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def output_qos():
    """Status outputs (fatigue, lifetime, diagnostics): reliable, last 100."""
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
    doc = read_yaml(path, "parameter")
    if not isinstance(doc, dict):
        raise UserError(f"parameter file {path!r} must map node names to ros__parameters")


def _rcl_message(exc) -> str:
    """rcl's error text without its source locations (', at /project/src/...:123')."""
    return re.sub(r",? at /\S+:\d+", "", str(exc)).replace("failed to initialize rcl: ", "").strip()


def init(args=None):
    """rclpy.init without rclpy's signal handlers: the nodes own SIGINT/SIGTERM (StopFlag).
    The --params-file arguments are checked first (check_params_file); any other argument rcl
    refuses is a UserError too."""
    for path in params_files(list(sys.argv if args is None else args)):
        check_params_file(path)
    ensure_ament_prefix()                  # (the venv's share/ for the type support lookup)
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
        self.drop = False
        self._tmp = tempfile.TemporaryFile()
        self._saved = os.dup(2)
        os.dup2(self._tmp.fileno(), 2)
        return self

    def __exit__(self, *exc):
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
    ex = None
    if events and os.environ.get("FLEXROBOT_EXECUTOR", "events") != "single":
        if EventsExecutor is not None:
            ex = EventsExecutor(context=node.context)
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
