"""player_node: publishes the recorded topics of an MCAP file (the graph's `ros2 bag play`,
absent from the wheels).

Each recorded message goes out as its stored CDR bytes (raw publish) with the recorded type, in
log-time order. ``rate`` > 0 paces the messages by their log time (sim time in flexrobot files)
divided by the rate; ``rate`` 0 publishes as fast as the subscribers keep up without loss:
reliable keep-all publishers block while a reader's queue is full, and ``wait_for_subscribers``
holds the start until the consumers are matched. The recorded /clock is replayed with the rest;
a file without /clock gets one synthesised from the log times (``clock``). Reliability and
durability follow each topic's recorded offered QoS. The node exits when the file is done and
every subscriber acknowledged every message.
"""

import sys
import time

import yaml

from flexrobot_fatigue import cdr, topics
from flexrobot_fatigue.errors import UserError
from flexrobot_fatigue.nodes import common
from flexrobot_sim.nodes.recorder_node import message_class


def recorded_qos(offered_yaml: str):
    """Publisher QoS for a recorded topic: keep all, reliability/durability as recorded."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    qos = common.stream_qos()
    try:
        profiles = yaml.safe_load(offered_yaml or "") or []
    except yaml.YAMLError:
        profiles = []
    if profiles and isinstance(profiles[0], dict):
        if str(profiles[0].get("reliability", "")).lower() == "best_effort":
            qos.reliability = ReliabilityPolicy.BEST_EFFORT
        if str(profiles[0].get("durability", "")).lower() == "transient_local":
            qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos


class PlayerNode:
    def __init__(self, node, executor, stop):
        self.node, self.executor, self.stop = node, executor, stop
        self.log = node.get_logger()
        p = common.param
        self.path = p(node, "bag", "", "MCAP file to play")
        self.rate = float(p(node, "rate", 1.0, "playback speed (sim s per wall s); 0 = as fast as subscribers keep up"))
        self.only = common.string_array_param(node, "topics", [], "topics to play (default: all)")
        self.clock = bool(p(node, "clock", True, "publish /clock (synthesised from log times if not recorded)"))
        self.clock_period_s = float(p(node, "clock_period_s", 0.01, "synthesised /clock period, sim s"))
        self.wait, self.wait_timeout_s, self.ack_timeout_s = common.delivery_params(node)
        if not self.path:
            raise UserError("player_node needs the parameter bag (an MCAP file)")
        if self.rate < 0:
            raise UserError(f"player_node parameter rate = {self.rate} must be >= 0")
        self.published = 0
        self.pubs: dict = {}            # topic -> publisher, made by run()

    def run(self) -> None:
        from mcap.exceptions import McapError
        from mcap.reader import make_reader

        try:
            f = open(self.path, "rb")
        except OSError as exc:
            raise UserError(f"cannot open MCAP file {self.path!r}: {exc.strerror}") from None
        with f:
            try:
                reader = make_reader(f)
                summary = reader.get_summary()
            except (McapError, ValueError) as exc:
                raise UserError(f"{self.path!r} is not a readable MCAP file: {exc}") from None
            if summary is None:
                raise UserError(f"{self.path!r} has no summary (an unfinished recording)")
            pubs, by_channel = {}, {}
            for cid, ch in summary.channels.items():
                if self.only and ch.topic not in self.only:
                    continue
                schema = summary.schemas.get(ch.schema_id)
                if schema is None or ch.message_encoding != "cdr":
                    self.log.warning(f"skipping {ch.topic}: not a ROS 2 CDR channel")
                    continue
                if ch.topic not in pubs:
                    try:
                        cls = message_class(schema.name)
                    except (ImportError, AttributeError, ValueError):
                        self.log.warning(f"skipping {ch.topic}: message type {schema.name} is not installed")
                        continue
                    pubs[ch.topic] = self.node.create_publisher(
                        cls, ch.topic, recorded_qos(ch.metadata.get("offered_qos_profiles", "")))
                by_channel[cid] = pubs[ch.topic]
            synth_clock = self.clock and topics.CLOCK not in pubs
            if synth_clock:
                from rosgraph_msgs.msg import Clock

                pubs[topics.CLOCK] = self.node.create_publisher(Clock, topics.CLOCK, common.stream_qos())
            if not self.clock and topics.CLOCK in pubs:
                by_channel = {c: p for c, p in by_channel.items() if p is not pubs[topics.CLOCK]}
            self.pubs = pubs
            common.wait_for_subscribers(self.node, self.executor, pubs, self.wait, self.wait_timeout_s, self.stop)
            self.log.info(f"playing {self.path}: {len(by_channel)} topics at rate "
                          f"{'max' if self.rate == 0 else f'{self.rate:g}'}")
            wall0 = time.monotonic()
            t0 = None
            next_clock = None
            for _schema, channel, message in reader.iter_messages(log_time_order=True):
                pub = by_channel.get(channel.id)
                if pub is None:
                    continue
                t = message.log_time
                if t0 is None:
                    t0 = t
                if self.rate > 0:
                    delay = wall0 + (t - t0) / 1e9 / self.rate - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                if synth_clock and (next_clock is None or t >= next_clock):
                    pubs[topics.CLOCK].publish(cdr.encode_clock(t))
                    next_clock = t + int(self.clock_period_s * 1e9)
                pub.publish(bytes(message.data))
                self.published += 1
                if self.published % 64 == 0:
                    self.executor.spin_once(timeout_sec=0)
                    if self.stop.requested:
                        self.log.info(f"{self.stop.signal_name}: stopping playback")
                        break
        wall = time.monotonic() - wall0
        self.log.info(f"played {self.published} messages in {wall:.3f} s")


def _serve(node, executor, stop) -> None:
    player = PlayerNode(node, executor, stop)
    player.run()
    common.wait_acked(player.pubs, player.ack_timeout_s, log=player.log, stop=stop)


def main(args=None):
    return common.run_node("player_node", _serve, args)


if __name__ == "__main__":
    sys.exit(main())
