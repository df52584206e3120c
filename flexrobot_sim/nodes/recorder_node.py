"""recorder_node: records topics into a rosbag2-compatible MCAP file (mcap_writer.Ros2McapWriter).

Raw subscriptions (the exact CDR bytes as received), reliable + keep-all QoS so nothing is
dropped at the sim node's rates (a slow recorder throttles the publisher instead); the latched
topics (LATCHED: RUN_INFO and ROBOT_DESCRIPTION, the URDF) transient local, so a recorder started
after the sim node still gets them. On SIGINT/SIGTERM it drains what DDS already held at the
signal (messages that arrive later are not recorded, so a live stream cannot keep it open),
writes the run metadata records (topics.META_RUN, META_POINTS from the latest RUN_INFO) and closes a valid indexed file.

Loss it can detect is reported (log warnings, and a ``flexrobot.recorder`` metadata record):
gaps in the sample times of the stress stream (decoded: what the fatigue analysis reads), steps
well above the regular one between the stamps of the other stamped streams (one message per
batch, so a lost message shows as a double step), and DDS "message lost" events.

Log time of each message: ``log_time: sim`` (default) = the sim time it carries (the stamp of
its leading Header/Time; for unstamped types the latest sim time seen), as write_run_mcap does;
``receive`` = wall-clock time when the message is taken, as rosbag2 does. Publish time = log time.
The robot description (latched, sent once at the sim node's start) is logged at the start of the
recorded data, the earliest stamp received: it is held until the close or the flush
(``flush_interval_s``) one whole flush period after the first stamped message, whichever comes
first (by then every message of the first batch has arrived: the topics' messages arrive in no
fixed order), so a late recorder's file begins with the URDF too (at the close, with no stamped
message: at 0). The channel keeps the offered transient-local QoS, so rosbag2 replay and Foxglove
latch it.

Output: the ``output`` parameter, else flexrobot_<date>_<time>.mcap in the user data directory
(paths.user_data_dir), logged with its full path at start. A failed write (ENOSPC, EIO) ends the
recording at once: one error line naming the file and the error, exit code 1, the file closed as
far as the disk takes it.
"""

import errno
import functools
import json
import sys
import time
from pathlib import Path

from rclpy.event_handler import SubscriptionEventCallbacks

from flexrobot_common import cdr, mcap_writer, ros_node, ros_params, run_info, topics
from flexrobot_common.errors import UserError
from flexrobot_common.paths import default_recording
from flexrobot_common.ros_messages import message_class
from flexrobot_sim import streams

DESCRIPTION_TYPE = "std_msgs/msg/String"
LATCHED = (topics.RUN_INFO, topics.ROBOT_DESCRIPTION)    # transient local: sent once, kept for late joiners


def recorded_topics() -> dict[str, str]:
    """What the recorder records by default, with the types: every topic sim_node publishes
    (streams.published_topics) and the robot description."""
    return {**streams.published_topics(), topics.ROBOT_DESCRIPTION: DESCRIPTION_TYPE}


def is_stamped(type_name: str) -> bool:
    """True when the type's first field is a std_msgs/Header or builtin_interfaces/Time, or the type
    is the arm markers' MarkerArray (stamped by its first marker: cdr.marker_array_stamp_ns)."""
    if type_name == topics.SIM_TOPICS[topics.ARM_MARKERS]:
        return True
    for line in mcap_writer.message_definition(type_name).splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        return line.split()[0] in ("std_msgs/Header", "Header", "builtin_interfaces/Time")
    return False


class TopicStats:
    """Message count of one topic and the loss its stamps or sample times reveal (ROS-free)."""

    __slots__ = ("type_name", "stamped", "samples", "count", "lost_seq", "last_t_ns", "dt_ns", "gaps",
                 "gap_samples", "dds_lost")

    def __init__(self, type_name: str, *, samples: bool = False):
        self.type_name = type_name
        self.stamped = is_stamped(type_name)
        self.samples = samples                 # check the sample times (a batched JointTrajectory)
        self.count = 0
        self.lost_seq = 0
        self.last_t_ns = None
        self.dt_ns = 0
        self.gaps = 0
        self.gap_samples = 0
        self.dds_lost = 0

    def check_stamp(self, stamp_ns: int) -> str | None:
        """A regularly stamped stream (one message per batch): a step well above the regular one
        means messages are missing; returns the warning, if any."""
        warning = None
        if self.last_t_ns is not None:
            step = stamp_ns - self.last_t_ns
            if step <= 0:
                self.dt_ns = 0                     # a new run (or a second publisher): relearn
            elif self.dt_ns and step > 1.5 * self.dt_ns:
                lost = round(step / self.dt_ns) - 1
                self.lost_seq += lost
                warning = (f"about {lost} message(s) missing between t = {self.last_t_ns / 1e9:.6f} s "
                           f"and {stamp_ns / 1e9:.6f} s")
            elif not self.dt_ns:
                self.dt_ns = step
        self.last_t_ns = stamp_ns
        return warning

    def check_samples(self, t_ns) -> str | None:
        """Sample times t_ns of the next batch: a gap well above the sample step since the last
        batch means samples are missing; returns the warning, if any."""
        if len(t_ns) == 0:
            return None
        warning = None
        if len(t_ns) > 1:
            self.dt_ns = int(t_ns[1] - t_ns[0])
        if self.last_t_ns is not None and self.dt_ns > 0:
            gap = int(t_ns[0] - self.last_t_ns)
            if gap > 1.5 * self.dt_ns:
                missing = round(gap / self.dt_ns) - 1
                self.gaps += 1
                self.gap_samples += missing
                warning = (f"{missing} sample(s) missing between t = {self.last_t_ns / 1e9:.6f} s "
                           f"and {t_ns[0] / 1e9:.6f} s")
        self.last_t_ns = int(t_ns[-1])
        return warning

    def report(self) -> dict:
        return {"messages": self.count, "lost_messages": self.lost_seq, "sample_gaps": self.gaps,
                "missing_samples": self.gap_samples, "dds_lost": self.dds_lost}


class RecordingFailed(Exception):
    """The MCAP file could not be written (disk full, I/O error): an environment failure (exit 1)."""


def write_failure_text(path, exc: OSError) -> str:
    """'cannot write <path>: <errno text> (<ERRNO>)' for a failed write."""
    code = f" ({errno.errorcode[exc.errno]})" if exc.errno in errno.errorcode else ""
    return f"cannot write {path}: {exc.strerror or exc}{code}"


class RecorderNode:
    def __init__(self, node, executor, stop=None):
        self.node = node
        self.executor = executor
        self.stop = stop
        self.log = node.get_logger()
        output = ros_params.param(node, "output", "", "MCAP file to write ('' = the user data directory, "
                                                  "flexrobot_<date>_<time>.mcap)")
        default_topics = list(recorded_topics())
        self.topic_names = ros_params.string_array_param(
            node, "topics", default_topics, "topics to record (default: everything sim_node publishes, "
                                            "with /robot_description)")
        # (limits of chunk_size, flush_interval_s: ros_params.PARAM_LIMITS)
        self.log_time_mode = ros_params.param(node, "log_time", "sim", "MCAP log time: sim (message stamp) or receive")
        if self.log_time_mode not in ("sim", "receive"):
            raise UserError(f"recorder parameter log_time must be 'sim' or 'receive', got {self.log_time_mode!r}")
        chunk = ros_params.param(node, "chunk_size", 1 << 20, "MCAP chunk size, bytes")
        compression = ros_params.param(node, "compression", "zstd", "chunk compression: zstd, lz4, none")
        flush_s = ros_params.param(node, "flush_interval_s", 1.0,
                               "close a chunk at least this often (wall s): bounds what a hard kill loses",
                               note="0 = only when a chunk is full")
        # (after every check: a refused parameter leaves no data directory behind)
        self.output = str(Path(output).absolute() if output else default_recording())
        self.bag = mcap_writer.Ros2McapWriter(self.output, chunk_size=chunk, compression=compression)
        self.failure: OSError | None = None      # the first failed write: recording ends there
        self.known_types = recorded_topics()
        self.stats: dict[str, TopicStats] = {}
        self.subs = {}
        self.closing = False
        self._registered: set[str] = set()
        self.run_info: dict | None = None
        self.sim_now_ns = 0
        self.start_ns: int | None = None        # the earliest stamp received: the start of the data
        self._held: list[tuple[str, bytes]] = []    # the robot description, until the first flush or close
        self._start_settled = False             # a flush has passed since the first stamp
        self.work = ros_node.WorkCounter()
        self._pending_topics = [t for t in self.topic_names]
        self._subscribe_known()
        self.jobs = [ros_node.Every(0.5, self._discover)]
        if flush_s > 0:
            self.jobs.append(ros_node.Every(flush_s, self._flush))
        self.log.info(f"recording {len(self.topic_names)} topics to {self.output}")

    # -- subscriptions ------------------------------------------------------------------------
    def _subscribe_known(self) -> None:
        for topic in list(self._pending_topics):
            type_name = self.known_types.get(topic)
            if type_name is not None:
                self._subscribe(topic, type_name)

    def _discover(self) -> None:
        if not self._pending_topics:
            return
        graph = dict(self.node.get_topic_names_and_types())
        for topic in list(self._pending_topics):
            types = graph.get(topic)
            if types:
                self._subscribe(topic, types[0])

    def _subscribe(self, topic: str, type_name: str) -> None:
        self._pending_topics.remove(topic)
        self.stats[topic] = TopicStats(type_name, samples=topic == topics.STRESS)
        qos = ros_node.run_info_reader_qos() if topic in LATCHED else ros_node.stream_qos()
        callback = functools.partial(self._on_message, topic)
        events = SubscriptionEventCallbacks(message_lost=functools.partial(self._on_lost, topic))
        try:
            self.subs[topic] = self.node.create_subscription(message_class(type_name), topic, callback, qos,
                                                             raw=True, event_callbacks=events)
        except Exception:   # noqa: BLE001 - an rmw without the message-lost event: subscribe without it
            self.subs[topic] = self.node.create_subscription(message_class(type_name), topic, callback, qos,
                                                             raw=True)

    def _on_lost(self, topic, info) -> None:
        n = int(getattr(info, "total_count_change", 0))
        if n:
            self.stats[topic].dds_lost += n
            self.log.warning(f"DDS reports {n} lost message(s) on {topic}")

    # -- messages ------------------------------------------------------------------------------
    def _fail(self, exc: OSError) -> None:
        """A write failed (ENOSPC, EIO, ...): stop recording now, close() reports it."""
        self.failure = self.failure or exc
        self.closing = True
        if self.stop is not None:
            self.stop.requested = True

    def _flush(self) -> None:
        if self.failure is not None:
            return
        try:
            if self._held and self.start_ns is not None:
                if self._start_settled:
                    self._write_held(self.start_ns)
                self._start_settled = True        # (one whole flush period after a stamp: the next one)
            self.bag.flush()
        except OSError as exc:
            self._fail(exc)

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.closing:
            return               # arrived after the stop marker (or a failed write): the file ends there
        self.work.tick()
        st = self.stats[topic]
        try:
            self._write(topic, st, data)
        except OSError as exc:
            self._fail(exc)

    def _register(self, topic: str, st: TopicStats) -> None:
        if topic not in self._registered:
            self._registered.add(topic)
            offered = [e.qos_profile for e in self.node.get_publishers_info_by_topic(topic)]
            self.bag.add_topic(topic, st.type_name, offered or None)

    def _write_held(self, log_time: int) -> None:
        """Write the held robot description(s) at log_time (the start of the recorded data)."""
        held, self._held = self._held, []
        for topic, data in held:
            self.bag.write(topic, data, log_time)
            self.stats[topic].count += 1

    def _write(self, topic: str, st: TopicStats, data: bytes) -> None:
        self._register(topic, st)          # (now: the offered QoS of a publisher that may leave soon)
        stamp = None
        if st.stamped:
            try:
                stamp = (cdr.marker_array_stamp_ns(data) if st.type_name == topics.SIM_TOPICS[topics.ARM_MARKERS]
                         else cdr.leading_stamp_ns(data))
                self.sim_now_ns = max(self.sim_now_ns, stamp)
                self.start_ns = stamp if self.start_ns is None else min(self.start_ns, stamp)
            except ValueError:
                stamp = None
        if self.log_time_mode == "sim":
            if topic == topics.ROBOT_DESCRIPTION:
                self._held.append((topic, data))         # written by _flush or close, at start_ns
                return
            log_time = stamp if stamp is not None else self.sim_now_ns
        else:
            log_time = time.time_ns()
        self.bag.write(topic, data, log_time)
        st.count += 1
        warning = None
        if st.samples:
            try:
                warning = st.check_samples(cdr.decode_trajectory(data).t_ns)
            except ValueError:
                pass                               # not ours to judge: recorded as received
        elif stamp is not None and topic in topics.SIM_TOPICS:     # the regular per-batch streams
            warning = st.check_stamp(stamp)
        if warning:
            self.log.warning(f"{topic}: {warning}")
        if topic == topics.RUN_INFO:
            try:
                self.run_info = run_info.parse_run_info(cdr.decode_string(data))
            except ValueError as exc:
                self.log.warning(f"ignoring run info: {exc}")

    # -- closing -------------------------------------------------------------------------------
    def loss_report(self) -> dict:
        return {t: s.report() for t, s in self.stats.items()}

    def close(self) -> None:
        """Write the metadata records and close the file; RecordingFailed (one line naming the
        file and the error) when a write failed, then or before: never "no loss detected"."""
        if self.failure is None:
            try:
                self._write_held(self.sim_now_ns if self.start_ns is None else self.start_ns)
            except OSError as exc:
                self.failure = exc
        report = self.loss_report()
        total = sum(r["messages"] for r in report.values())
        try:
            if self.failure is None:
                self._close_bag(report)
            else:
                self.bag.close()             # what the disk still takes keeps a summary
        except OSError as exc:
            self.failure = self.failure or exc
        if self.failure is not None:
            raise RecordingFailed(f"{write_failure_text(self.output, self.failure)}; the recording is "
                                  f"incomplete ({total} message(s) received; what was not on disk is lost)")
        self._report_loss(report, total)

    def _close_bag(self, report: dict) -> None:
        if self.run_info is not None:
            for name in (topics.META_RUN, topics.META_POINTS):
                if isinstance(self.run_info.get(name), dict):
                    self.bag.add_metadata(name, self.run_info[name])
        self.bag.add_metadata("flexrobot.recorder", {"loss_report": json.dumps(report, sort_keys=True)})
        self.bag.close()

    def _report_loss(self, report: dict, total: int) -> None:
        lost = {t: r for t, r in report.items()
                if r["lost_messages"] or r["missing_samples"] or r["dds_lost"]}
        if lost:
            self.log.warning(f"closed {self.output}: {total} messages; detected loss: {json.dumps(lost)}")
        else:
            self.log.info(f"closed {self.output}: {total} messages on {len(self.bag.topics)} topics, "
                          f"no loss detected")


def _serve(node, executor, stop) -> None:
    rec = RecorderNode(node, executor, stop)

    def on_stop():
        if rec.failure is None:
            node.get_logger().info(f"{stop.signal_name or 'stop'}: draining and closing")

    try:
        ros_node.serve_until_stopped(node, executor, stop, rec.work, jobs=rec.jobs, on_stop=on_stop)
        rec.closing = True
    finally:
        rec.close()            # also after an error or a second Ctrl-C: the file stays valid


def main(args=None):
    # RecordingFailed: the disk refused a write (exit 1, an environment failure, not a user mistake)
    return ros_node.run_node("recorder_node", _serve, args, failures=(RecordingFailed,),
                           failure_prefix="recording failed")


if __name__ == "__main__":
    sys.exit(main())
