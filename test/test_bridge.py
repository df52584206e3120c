"""`flexrobot bridge`: a real WebSocket client on localhost (the Foxglove WebSocket protocol, written
here with the standard library: the `websockets` package is not installed) subscribes to the stress
and marker channels and receives exactly the bytes the sim publishes; a bad or taken port is one
error line, exit 2."""

import base64
import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from ros_helpers import REPO, NodeProcess, collect, nodes_stopped, ros_node, spin_until
from visualization_msgs.msg import MarkerArray

from flexrobot_common import cdr, topics
from flexrobot_common.paths import config_file
from flexrobot_sim.bridge import bridged_topics
from flexrobot_sim.dynamics.model import build_model
from flexrobot_sim.foxglove_layout import SHIPPED_POINTS, layout_json
from flexrobot_sim.markers import ArmGeometry
from flexrobot_sim.robot import load_robot

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")


class FoxgloveClient:
    """The client side of the Foxglove WebSocket protocol: handshake, JSON ops, binary messageData."""

    def __init__(self, port: int, timeout_s: float = 30.0):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                           f"Sec-WebSocket-Protocol: {', '.join(SUBPROTOCOLS)}\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            assert chunk, "the server closed the connection during the handshake"
            head += chunk
        head, self.buf = head.split(b"\r\n\r\n", 1)
        status = head.split(b"\r\n")[0]
        assert b" 101 " in status, status
        self.protocol = re.search(rb"(?i)sec-websocket-protocol:\s*(\S+)", head).group(1).decode()
        self.channels: dict[str, dict] = {}        # topic -> advertised channel

    def _read(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(65536)
            assert chunk, "the server closed the connection"
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def frame(self) -> tuple[int, bytes]:
        """The next complete message (opcode, payload); answers pings."""
        data, first_op = b"", None
        while True:
            b0, b1 = self._read(2)
            op, n = b0 & 0x0F, b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._read(8))[0]
            mask = self._read(4) if b1 & 0x80 else None
            payload = self._read(n)
            if mask:
                payload = bytes(c ^ mask[i % 4] for i, c in enumerate(payload))
            if op == 9:
                self.send(payload, opcode=10)
                continue
            first_op = op if first_op is None else first_op
            data += payload
            if b0 & 0x80:
                return first_op, data

    def send(self, payload: bytes, opcode: int = 1) -> None:
        mask = os.urandom(4)
        n = len(payload)
        head = bytes([0x80 | opcode])
        head += bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
        self.sock.sendall(head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(payload)))

    def read_json_until(self, done):
        while True:
            op, data = self.frame()
            if op == 1:
                msg = json.loads(data)
                if msg.get("op") == "advertise":
                    self.channels.update({c["topic"]: c for c in msg["channels"]})
                if done(msg):
                    return msg

    def subscribe(self, topic_ids: dict[str, int]) -> None:
        subs = [{"id": sid, "channelId": self.channels[t]["id"]} for t, sid in topic_ids.items()]
        self.send(json.dumps({"op": "subscribe", "subscriptions": subs}).encode())

    def close(self) -> None:
        self.sock.close()


def start_bridge(env, port: int = 0):
    proc = subprocess.Popen([sys.executable, "-m", "flexrobot_sim.cli", "bridge", "--port", str(port)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO)
    line = proc.stdout.readline()
    m = re.search(r"ws://127\.0\.0\.1:(\d+)", line)
    assert m, f"bridge did not start: {line}{proc.stdout.read() if proc.poll() is not None else ''}"
    return proc, int(m.group(1))


def test_bridge_forwards_what_the_sim_publishes(ros_env, tmp_path):
    from trajectory_msgs.msg import JointTrajectory

    bridge, port = start_bridge(ros_env)
    client = sim = None
    try:
        client = FoxgloveClient(port)
        assert client.protocol in SUBPROTOCOLS
        client.read_json_until(lambda m: {topics.STRESS, topics.ARM_MARKERS} <= set(client.channels))
        ch = client.channels[topics.STRESS]
        assert (ch["encoding"], ch["schemaName"], ch["schemaEncoding"]) == \
            ("cdr", "trajectory_msgs/msg/JointTrajectory", "ros2msg")
        assert client.channels[topics.ARM_MARKERS]["schemaName"] == "visualization_msgs/msg/MarkerArray"
        assert "MSG: std_msgs/Header" in ch["schema"]        # the complete definition, as in the MCAP files
        sub_ids = {topics.STRESS: 1, topics.ARM_MARKERS: 2}
        client.subscribe(sub_ids)
        published = {topics.STRESS: [], topics.ARM_MARKERS: []}
        received = {1: [], 2: []}
        with ros_node(ros_env) as (node, ex):
            from visualization_msgs.msg import MarkerArray as MA

            collect(node, topics.STRESS, JointTrajectory, published[topics.STRESS])
            collect(node, topics.ARM_MARKERS, MA, published[topics.ARM_MARKERS])
            # the probe and the bridge on both topics before the sim starts (so the probe sees everything)
            sim = NodeProcess("sim_node", {"real_time_factor": 1.0, "cycles": 0, "wait_timeout_s": 60.0,
                                           "wait_for_subscribers": [f"{topics.STRESS}=2", f"{topics.ARM_MARKERS}=2"]},
                              ros_env, tmp_path)
            with nodes_stopped(sim):
                client.sock.settimeout(0.05)
                deadline = time.monotonic() + 120
                while min(len(v) for v in received.values()) < 5:
                    assert time.monotonic() < deadline, f"received {[len(v) for v in received.values()]}\n{sim.log}"
                    assert sim.proc.poll() is None, sim.log
                    ex.spin_once(timeout_sec=0)
                    try:
                        op, data = client.frame()
                    except TimeoutError:
                        continue
                    if op == 2 and data[0] == 0x01:           # messageData: op, subscription id, log time, payload
                        sid, _log_time = struct.unpack_from("<IQ", data, 1)
                        received[sid].append(data[13:])
                assert sim.stop() == 0, sim.log
                spin_until(ex, lambda: all(len(published[t]) >= len(received[sub_ids[t]]) for t in sub_ids), 30,
                           "the probe")
        by_stamp = {t: {cdr.leading_stamp_ns(d) if t == topics.STRESS else cdr.marker_array_stamp_ns(d): bytes(d)
                        for d in v} for t, v in published.items()}
        for data in received[1]:
            got = cdr.decode_trajectory(data)
            sent = by_stamp[topics.STRESS][got.stamp_ns]
            assert data == sent                                      # the very bytes the sim published
            want = cdr.decode_trajectory(sent)
            assert got.joint_names == want.joint_names and got.joint_names[0].endswith(".sigma")
            np.testing.assert_array_equal(got.positions, want.positions)
            assert got.positions.shape[0] > 1 and np.all(np.isfinite(got.positions))
        for data in received[2]:
            msg = deserialize_message(data, MarkerArray)
            assert data == by_stamp[topics.ARM_MARKERS][cdr.marker_array_stamp_ns(data)]
            assert any(m.ns == "links_x20" and len(m.points) > 2 for m in msg.markers)
    finally:
        if client is not None:
            client.close()
        if bridge.poll() is None:
            bridge.send_signal(signal.SIGINT)
        out = bridge.communicate(timeout=30)[0]
    assert bridge.returncode == 0, out
    assert "stopped after forwarding" in out and topics.STRESS in out


@pytest.mark.parametrize("port", ["70000", "-1", "taken"])
def test_bad_port_is_one_line_exit_2(ros_env, port):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        if port == "taken":
            port = str(busy.getsockname()[1])
        done = subprocess.run([sys.executable, "-m", "flexrobot_sim.cli", "bridge", "--port", port],
                              env=ros_env, capture_output=True, text=True, timeout=60, cwd=REPO)
    assert done.returncode == 2
    lines = (done.stdout + done.stderr).strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexrobot: error: ") and port in lines[0], lines


def test_shipped_foxglove_layout_is_current_and_shows_the_graphs_topics():

    shipped = json.loads(config_file("foxglove_layout.json").read_text())
    assert shipped == json.loads(layout_json())

    def panels(node):
        if node.get("type") == "panel":
            yield node
        for item in node.get("items", []):
            yield from panels(item["content"])

    found = {p["panelType"]: p for p in panels(shipped["content"])}
    assert {"ThreeDee", "Plot", "DiagnosticsSummary"} <= set(found)
    assert found["ThreeDee"]["config"]["topics"][topics.ARM_MARKERS]["visible"] is True
    assert found["DiagnosticsSummary"]["config"]["topicToRender"] == topics.DIAGNOSTICS
    plotted = {s["value"].split(".points")[0] for p in panels(shipped["content"]) if p["panelType"] == "Plot"
               for s in p["config"]["paths"]}
    assert plotted == {topics.STRESS, topics.FATIGUE, topics.LIFETIME} and plotted <= set(bridged_topics())
    # the labels name the shipped robot's first stress points, in the stream's order
    robot = load_robot()
    assert list(SHIPPED_POINTS) == ArmGeometry.of(robot, build_model(robot)).point_names[:4]
