"""player_node: publishes the recorded topics of an MCAP file (the graph's `ros2 bag play`,
absent from the wheels).

Each recorded message goes out as its stored CDR bytes (raw publish) with the recorded type, in
log-time order. ``rate`` > 0 paces the messages by their log time (sim time in flexrobot files)
divided by the rate; ``rate`` 0 publishes as fast as the subscribers keep up without loss:
reliable keep-all publishers block while a reader's queue is full. The start waits for the
consumers: ``wait_for_subscribers`` ('<topic>=<count>') if given, else (``wait_for_consumers``,
default true) until the stress and run-info topics have a subscriber and every subscription the
graph shows on a played topic is matched, at most ``wait_timeout_s``; the end log line counts
the messages per topic and warns about topics published to no subscriber. The file is read by
the project's CRC-checked reader (flexrobot_common.mcap_reader): a damaged file is an error, a
truncated one too unless ``allow_truncated``. The recorded /clock is replayed with the rest;
a file without /clock gets one synthesised from the log times (``clock``). Reliability and
durability follow each topic's recorded offered QoS: the latched topics of a flexrobot recording
(run info, /robot_description with the URDF) go out transient local, so RViz or Foxglove joining
while the file plays still get the robot. The node exits when the file is done and
every subscriber acknowledged every message.
"""

import sys
import time

import yaml
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from flexrobot_common import cdr, ros_node, ros_params, topics
from flexrobot_common.errors import UserError
from flexrobot_common.mcap_reader import read_mcap
from flexrobot_common.ros_messages import message_class


def recorded_qos(offered_yaml: str):
    """Publisher QoS for a recorded topic: keep all, reliability/durability as recorded."""
    qos = ros_node.stream_qos()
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
        p = ros_params.param
        self.path = p(node, "bag", "", "MCAP file to play")
        self.rate = float(p(node, "rate", 1.0, "playback speed (sim s per wall s); 0 = as fast as subscribers keep up"))
        self.only = ros_params.string_array_param(node, "topics", [], "topics to play (default: all)")
        self.clock = bool(p(node, "clock", True, "publish /clock (synthesised from log times if not recorded)"))
        self.clock_period_s = float(p(node, "clock_period_s", 0.01, "synthesised /clock period, sim s"))
        self.wait, self.wait_timeout_s, self.ack_timeout_s = ros_params.delivery_params(node)
        self.wait_for_consumers = bool(p(node, "wait_for_consumers", True,
                                         "without wait_for_subscribers: start once the stress and run-info "
                                         "topics have subscribers (and the graph's subscriptions are matched)"))
        self.allow_truncated = bool(p(node, "allow_truncated", False, "play the intact part of a truncated MCAP"))
        if not self.path:
            raise UserError("player_node needs the parameter bag (an MCAP file)")
        if self.rate < 0:
            raise UserError(f"player_node parameter rate = {self.rate} must be >= 0")
        self.published = 0
        self.per_topic: dict[str, int] = {}       # topic -> messages published
        self.max_matched: dict[str, int] = {}     # topic -> most subscribers seen matched while playing
        self.pubs: dict = {}            # topic -> publisher, made by run()

    def run(self) -> None:
        records = read_mcap(self.path, self.only or None, allow_truncated=self.allow_truncated,
                            hint="pass -p allow_truncated:=true to play the intact part")
        if records.truncated:
            self.log.warning(f"{self.path} is truncated: playing its {len(records.messages)} intact messages")
        pubs, by_channel = {}, {}
        for cid, ch in records.channels.items():
            if self.only and ch.topic not in self.only:
                continue
            schema = records.schemas.get(ch.schema_id)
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
            pubs[topics.CLOCK] = self.node.create_publisher(Clock, topics.CLOCK, ros_node.stream_qos())
        if not self.clock and topics.CLOCK in pubs:
            by_channel = {c: p for c, p in by_channel.items() if p is not pubs[topics.CLOCK]}
        self.pubs = pubs
        if self.wait:
            ros_node.wait_for_subscribers(self.node, self.executor, pubs, self.wait, self.wait_timeout_s, self.stop)
        elif self.wait_for_consumers:
            self._wait_for_consumers()
        topic_of = {id(p): t for t, p in pubs.items()}
        self.log.info(f"playing {self.path}: {len(records.messages)} messages on {len(by_channel)} topics at rate "
                      f"{'max' if self.rate == 0 else f'{self.rate:g}'}; subscribers: {self._matched()}")
        self._note_matched()
        wall0 = time.monotonic()
        t0 = None
        next_clock = None
        for message in records.in_log_time_order():
            pub = by_channel.get(message.channel_id)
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
            topic = topic_of[id(pub)]
            self.per_topic[topic] = self.per_topic.get(topic, 0) + 1
            if self.published % 64 == 0:
                self._note_matched()
                self.executor.spin_once(timeout_sec=0)
                if self.stop.requested:
                    self.log.info(f"{self.stop.signal_name}: stopping playback")
                    break
        self._note_matched()
        wall = time.monotonic() - wall0
        self.log.info(f"played {self.published} messages in {wall:.3f} s: "
                      + ", ".join(f"{t} {n} (to {self.max_matched.get(t, 0)} subscriber(s))"
                                  for t, n in sorted(self.per_topic.items())))
        unheard = sorted(t for t, n in self.per_topic.items() if n and not self.max_matched.get(t))
        if unheard and len(unheard) == len(self.per_topic):
            self.log.warning(f"published all {self.published} messages to no subscriber: nobody received them")
        elif topics.STRESS in unheard:
            self.log.warning(f"published to no subscriber on {', '.join(unheard)}")
        elif unheard:                   # (consumers of some topics only, e.g. a fatigue node)
            self.log.info(f"no subscriber on {', '.join(unheard)}")

    def _matched(self) -> dict[str, int]:
        return {t: p.get_subscription_count() for t, p in self.pubs.items()}

    def _note_matched(self) -> None:
        for t, n in self._matched().items():
            self.max_matched[t] = max(self.max_matched.get(t, 0), n)

    def _wait_for_consumers(self) -> bool:
        """The default start: until the stress topic (in a file without one: any played topic)
        and the run-info topic have a matched subscriber and every subscription the ROS graph
        shows on a played topic is matched; after wait_timeout_s, a warning and play anyway."""
        key = [t for t in (topics.STRESS, topics.RUN_INFO) if t in self.pubs]
        deadline = time.monotonic() + self.wait_timeout_s
        while not self.stop.requested:
            matched = self._matched()
            ready = all(matched[t] >= 1 for t in key) if key else any(matched.values())
            if ready and all(matched[t] >= self.node.count_subscribers(t) for t in self.pubs):
                return True
            if time.monotonic() > deadline:
                self.log.warning(f"no consumer of {', '.join(key) or 'the played topics'} after "
                                 f"{self.wait_timeout_s:g} s: playing anyway (subscribers: {matched})")
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return False


def _serve(node, executor, stop) -> None:
    player = PlayerNode(node, executor, stop)
    player.run()
    ros_node.wait_acked(player.pubs, player.ack_timeout_s, log=player.log, stop=stop)


def main(args=None):
    return ros_node.run_node("player_node", _serve, args)


if __name__ == "__main__":
    sys.exit(main())
