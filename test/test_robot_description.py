"""/robot_description in every recording (issue 16): `flexrobot simulate -o` and the recorder node
(also when it starts after the sim node: the topic is latched) each store exactly one URDF message,
transient local in the channel's offered QoS, that mcap-ros2-support and rosbags both decode and
yourdfpy parses into the robot's joints; player_node re-latches it for a late subscriber."""

import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_helpers import NodeProcess, decode_everything, mcap_messages, nodes_stopped, ros_node, spin_until

from flexrobot_common import cdr, topics
from flexrobot_sim.cli import main
from flexrobot_sim.robot import load_robot
from flexrobot_sim.urdf import export_urdf


def decoded_descriptions(path: Path) -> tuple[list[str], list[str]]:
    """The /robot_description texts of a recording, decoded by mcap-ros2-support and by rosbags."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    with open(path, "rb") as f:
        by_mcap = [m.data for _s, _c, _m, m in make_reader(f, decoder_factories=[DecoderFactory()])
                   .iter_decoded_messages(topics=[topics.ROBOT_DESCRIPTION])]
    store = get_typestore(Stores.EMPTY)
    by_rosbags = []
    with Reader(path) as rd:
        conns = [c for c in rd.connections if c.topic == topics.ROBOT_DESCRIPTION]
        for c in conns:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        for c, _t, raw in rd.messages(connections=conns):
            by_rosbags.append(store.deserialize_cdr(raw, c.msgtype).data)
    return by_mcap, by_rosbags


def check_description(path: Path, robot, tmp_path: Path) -> int:
    """Exactly one /robot_description, decoded alike by both readers, transient local, parsed by
    yourdfpy into the robot's joints (names, axes, origins); returns its log time."""
    import yourdfpy

    _header, summary, msgs, _meta = mcap_messages(path)
    assert len(msgs[topics.ROBOT_DESCRIPTION]) == 1
    (ch,) = [c for c in summary.channels.values() if c.topic == topics.ROBOT_DESCRIPTION]
    assert summary.schemas[ch.schema_id].name == "std_msgs/msg/String"
    qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
    assert qos and all(q["durability"] == "transient_local" and q["reliability"] == "reliable" for q in qos)
    by_mcap, by_rosbags = decoded_descriptions(path)
    assert by_mcap == by_rosbags and len(by_mcap) == 1
    assert by_mcap[0] == cdr.decode_string(msgs[topics.ROBOT_DESCRIPTION][0][1])
    urdf = tmp_path / f"{path.stem}.urdf"
    urdf.write_text(by_mcap[0])
    u = yourdfpy.URDF.load(str(urdf), build_scene_graph=False, load_meshes=False)
    assert u.actuated_joint_names == robot.joint_names
    for ours in robot.joints:
        j = u.joint_map[ours.name]
        np.testing.assert_allclose(j.axis, ours.axis, rtol=0, atol=1e-15)
        np.testing.assert_allclose(j.origin[:3, 3], ours.offset_m, rtol=0, atol=1e-15)
    decode_everything(path)                   # and the rest of the file still decodes with both readers
    return msgs[topics.ROBOT_DESCRIPTION][0][0]


@pytest.mark.slow
def test_simulate_o_writes_one_latched_description_at_the_start(tmp_path):
    out = tmp_path / "run.mcap"
    robot_file = tmp_path / "robot.yaml"           # a robot of its own: the joints are not the shipped ones
    spec = yaml.safe_load(load_robot(None).to_yaml())
    spec["joints"][0]["name"] = "turret"
    spec["joints"][2]["axis"] = [0.0, 1.0, 0.0]
    robot_file.write_text(yaml.safe_dump(spec))
    robot = load_robot(str(robot_file))
    assert main(["simulate", "--robot", str(robot_file), "--cycles", "1", "-o", str(out)]) == 0
    assert check_description(out, robot, tmp_path) == 0          # at the first sample's time
    assert cdr.decode_string(mcap_messages(out)[2][topics.ROBOT_DESCRIPTION][0][1]) == export_urdf(robot)


def test_late_recorder_records_the_latched_description_and_the_player_relatches_it(ros_env, tmp_path):
    from std_msgs.msg import String

    from flexrobot_common.ros_node import run_info_reader_qos

    robot = load_robot(None)
    path = tmp_path / "late.mcap"
    sim = NodeProcess("sim_node", {"real_time_factor": 1.0, "cycles": 0}, ros_env, tmp_path)
    with nodes_stopped(sim):
        sim.wait_for_log("simulating", timeout=120)    # the URDF went out before: the recorder joins late
        rec = NodeProcess("recorder_node", {"output": str(path)}, ros_env, tmp_path)
        with nodes_stopped(rec):
            rec.wait_for_log("recording", timeout=60)
            time.sleep(3.0)                           # (3 s of the endless run recorded)
            assert rec.stop() == 0, rec.log
        assert sim.stop() == 0, sim.log
    _h, _s, msgs, _m = mcap_messages(path)
    t_desc = check_description(path, robot, tmp_path)
    first_ns = min(t for topic, v in msgs.items() if topic in topics.SIM_TOPICS for t, _ in v)
    assert t_desc == first_ns > 0                    # at the start of the recorded data, not at 0

    # player_node republishes it transient local: a subscriber that joins after it went out gets it
    got: list = []
    with ros_node(ros_env) as (node, ex):
        info = node.create_subscription(String, topics.RUN_INFO, lambda _m: None, run_info_reader_qos(), raw=True)
        player = NodeProcess("player_node", {"bag": str(path), "rate": 1.0,
                                             "wait_for_subscribers": [f"{topics.RUN_INFO}=1"]}, ros_env, tmp_path)
        with nodes_stopped(player):
            player.wait_for_log("playing", timeout=60)
            late = node.create_subscription(String, topics.ROBOT_DESCRIPTION, got.append, run_info_reader_qos(),
                                            raw=True)
            spin_until(ex, lambda: got, 30, "/robot_description from the player")
            assert player.wait(60) == 0, player.log
        node.destroy_subscription(late)
        node.destroy_subscription(info)
    assert len(got) == 1 and cdr.decode_string(got[0]) == export_urdf(robot)
