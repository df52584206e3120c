"""The graph's topics live to Foxglove over its WebSocket protocol, without ROS on the viewer's side.

`flexrobot bridge` subscribes to the topics of topics.py with rclpy (raw: the exact CDR bytes) and
forwards every message to the clients of a Foxglove WebSocket server (foxglove-sdk), one channel
per topic with message encoding ``cdr`` and a ``ros2msg`` schema holding the type's complete
definition (mcap_writer.message_definition, as the MCAP files carry it): the Foxglove app decodes
them as it decodes a recording. Log time = the wall clock at arrival (what a live view plots
against; the sim time is in every message's own stamp).

The subscriptions never slow the graph down: reliable, keep the last BRIDGE_DEPTH messages (a
slow client loses old messages, the sim's keep-all publishers are not blocked by the bridge);
run info and the robot description are transient local, so a bridge started late still gets them.
Only subscribed channels are sent (the SDK drops messages nobody subscribed to).
"""

from __future__ import annotations

import socket

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from flexrobot_common import topics
from flexrobot_common.errors import UserError
from flexrobot_common.mcap_writer import message_definition
from flexrobot_common.ros_messages import message_class

BRIDGE_DEPTH = 100              # per topic: a second or more of every stream at the sim's rates
DEFAULT_PORT = 8765             # the Foxglove app's default for a Foxglove WebSocket connection
STRING_TYPE = "std_msgs/msg/String"
TRAJECTORY_TYPE = "trajectory_msgs/msg/JointTrajectory"
LATCHED = (topics.RUN_INFO, topics.ROBOT_DESCRIPTION)


def bridged_topics() -> dict[str, str]:
    """Every topic the bridge serves, with its ROS type: the sim's streams and markers, the run
    info, the fatigue result, the lifetime, the diagnostics and the robot description."""
    return {**topics.SIM_TOPICS, topics.RUN_INFO: STRING_TYPE, topics.FATIGUE: TRAJECTORY_TYPE,
            topics.LIFETIME: TRAJECTORY_TYPE, topics.DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
            topics.ROBOT_DESCRIPTION: STRING_TYPE}


def subscription_qos(topic: str) -> QoSProfile:
    """Reliable, keep last BRIDGE_DEPTH; transient local for the latched topics (LATCHED)."""
    latched = topic in LATCHED
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if latched else BRIDGE_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def checked_port(port: int, host: str) -> int:
    """A TCP port to serve on (0 = any free one); UserError when out of range or already taken
    (checked by binding it here: the SDK's own bind failure is a bare RuntimeError)."""
    if not 0 <= int(port) <= 65535:
        raise UserError(f"--port {port} is not a TCP port (0..65535)")
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)        # (as the SDK's server binds)
        try:
            s.bind((host, int(port)))
        except OSError as exc:
            raise UserError(f"cannot serve on {host}:{port}: {exc.strerror or exc}") from None
    return int(port)


class Bridge:
    """A Foxglove WebSocket server fed by raw rclpy subscriptions of bridged_topics()."""

    def __init__(self, node, *, host: str = "127.0.0.1", port: int = DEFAULT_PORT, topic_types=None):
        import foxglove  # why: the SDK starts a Rust runtime; only the bridge needs it

        self.node = node
        self.topic_types = dict(topic_types or bridged_topics())
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="flexrobot", host=host, port=port, context=self.context)
        except (RuntimeError, OverflowError) as exc:   # (a port taken between checked_port and here)
            raise UserError(f"cannot serve on {host}:{port}: {exc}") from None
        self.channels = {}
        self.counts = dict.fromkeys(self.topic_types, 0)
        for topic, type_name in self.topic_types.items():
            schema = foxglove.Schema(name=type_name, encoding="ros2msg", data=message_definition(type_name).encode())
            channel = foxglove.Channel(topic, message_encoding="cdr", schema=schema, context=self.context)
            self.channels[topic] = channel
            node.create_subscription(message_class(type_name), topic, self._forward(topic, channel),
                                     subscription_qos(topic), raw=True)

    @property
    def port(self) -> int:
        return self.server.port

    def _forward(self, topic: str, channel):
        def on_message(data: bytes) -> None:
            channel.log(bytes(data))
            self.counts[topic] += 1
        return on_message

    def close(self) -> None:
        self.server.stop()
