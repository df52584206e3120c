"""`flexrobot bridge [--port 8765] [--host 127.0.0.1]`: the graph live in the Foxglove app
(Open connection -> Foxglove WebSocket -> ws://HOST:PORT), no ROS on the viewer's machine.

Serves until Ctrl-C or SIGTERM (exit 0), then prints how many messages it forwarded per topic.
A port out of range or already in use is one error line, exit 2, before anything starts.
"""

import argparse
import sys

import rclpy

from flexrobot_common import ros_node
from flexrobot_sim.cli import main as cli_main

from .bridge import DEFAULT_PORT, Bridge, checked_port

SPIN_SLICE_S = 0.1          # wall s between looks at the stop flag


def _port(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None


def register(subparsers):
    p = subparsers.add_parser(
        "bridge", help="serve the ROS graph's topics to the Foxglove app over WebSocket",
        description="Subscribe to the flexrobot topics (arm markers, joint states, stresses, fatigue, lifetime, "
                    "diagnostics, run info, robot description) and serve them over the Foxglove WebSocket "
                    "protocol: in the Foxglove app, Open connection -> Foxglove WebSocket -> ws://HOST:PORT.")
    p.add_argument("--port", type=_port, default=DEFAULT_PORT, help=f"TCP port (default {DEFAULT_PORT}; 0 = any free)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1, this machine only; 0.0.0.0 = every interface)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    checked_port(args.port, args.host)             # (before ROS is up: a bad port is one line, exit 2)
    ros_node.init([])
    stop = ros_node.StopFlag()
    node = rclpy.create_node("flexrobot_bridge")
    executor = ros_node.make_executor(node)
    bridge = None
    try:
        bridge = Bridge(node, host=args.host, port=args.port)
        print(f"flexrobot bridge: serving {len(bridge.channels)} topics on ws://{args.host}:{bridge.port} "
              f"(Foxglove: Open connection -> Foxglove WebSocket); Ctrl-C stops", flush=True)
        while not stop.requested:
            executor.spin_once(timeout_sec=SPIN_SLICE_S)
        sent = {t: n for t, n in bridge.counts.items() if n}
        print(f"flexrobot bridge: {stop.signal_name}: stopped after forwarding "
              + (", ".join(f"{t} {n}" for t, n in sorted(sent.items())) or "nothing"), flush=True)
    finally:
        if bridge is not None:
            bridge.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv=None) -> int:
    """`python -m flexrobot_sim.cli_bridge` = `flexrobot bridge`."""
    return cli_main(["bridge", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
