"""Real rclpy on FastDDS: two nodes in separate processes exchange messages."""

import json
import subprocess
import sys
import textwrap

TALKER = textwrap.dedent("""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
    from std_msgs.msg import Float64MultiArray
    rclpy.init()
    node = rclpy.create_node("foundation_talker")
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = node.create_publisher(Float64MultiArray, "foundation/values", qos)
    deadline = node.get_clock().now().nanoseconds + 20_000_000_000
    while pub.get_subscription_count() == 0 and node.get_clock().now().nanoseconds < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    for k in range(10):
        pub.publish(Float64MultiArray(data=[float(k), 0.5 * k]))
    while node.get_clock().now().nanoseconds < deadline:  # stay until the listener has all
        rclpy.spin_once(node, timeout_sec=0.05)
        if pub.get_subscription_count() == 0:
            break
    node.destroy_node()
    rclpy.shutdown()
""")

LISTENER = textwrap.dedent("""
    import json, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
    from std_msgs.msg import Float64MultiArray
    rclpy.init()
    node = rclpy.create_node("foundation_listener")
    got = []
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(Float64MultiArray, "foundation/values", lambda m: got.append(list(m.data)), qos)
    deadline = node.get_clock().now().nanoseconds + 20_000_000_000
    while len(got) < 10 and node.get_clock().now().nanoseconds < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps(got))
    node.destroy_node()
    rclpy.shutdown()
""")


def test_two_processes_exchange_messages_over_dds(ros_env):
    listener = subprocess.Popen([sys.executable, "-c", LISTENER], env=ros_env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    talker = subprocess.Popen([sys.executable, "-c", TALKER], env=ros_env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = listener.communicate(timeout=60)
    talker.communicate(timeout=60)
    assert listener.returncode == 0, err
    received = json.loads(out.strip().splitlines()[-1])
    assert received == [[float(k), 0.5 * k] for k in range(10)]


def test_share_directory_found_without_ament_prefix_path():
    """The wheels leave AMENT_PREFIX_PATH unset; importing the packages leaves it so (no import side
    effects), and paths.share_directory() (ensure_ament_prefix, called explicitly) makes the index work."""
    code = ("import os, flexrobot_sim, flexrobot_fatigue; assert 'AMENT_PREFIX_PATH' not in os.environ;"
            "from flexrobot_common.paths import share_directory;"
            "from ament_index_python.packages import get_package_share_directory as g;"
            "import pathlib; p = share_directory(); assert p == pathlib.Path(g('flexrobot')); print(p);"
            "assert (p / 'package.xml').exists() and (p / 'config').is_dir()")
    env = {k: v for k, v in __import__("os").environ.items() if k != "AMENT_PREFIX_PATH"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().endswith("share/flexrobot")
