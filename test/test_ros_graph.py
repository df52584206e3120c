"""The node suite on real DDS, every node in its own process: a live run (sim -> recorder, fatigue
node, lifetime monitor), its recording read back by two readers, and offline == online: the
`flexrobot fatigue` CLI on the recording, fatigue_node replaying it and fatigue_node fed by
player_node all give the damage the live fatigue node published."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from ros_helpers import (
    SIM_PARAMS,
    NodeProcess,
    collect,
    decode_everything,
    fatigue_values,
    isolated_env,
    mcap_messages,
    nodes_stopped,
    ros_node,
    sim_wait,
    spin_until,
)

from flexrobot_common import cdr, topics
from flexrobot_sim.simulate import concat_results

REL = 1e-9
MINER = "elementary"          # damages below the endurance limit too: non-zero damage on a short run


def rel_close(a, b, rel=REL):
    return a == b or abs(a - b) <= rel * max(abs(a), abs(b))


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """One live run of the graph; what every test of this module examines."""
    from trajectory_msgs.msg import JointTrajectory

    work = tmp_path_factory.mktemp("live")
    env = isolated_env()
    rec_path = work / "live.mcap"
    state = work / "life.json"
    fatigue_out: list = []
    with ros_node(env) as (node, ex):
        sub = collect(node, topics.FATIGUE, JointTrajectory, fatigue_out)
        rec = NodeProcess("recorder_node", {"output": str(rec_path)}, env, work)
        fat = NodeProcess("fatigue_node", {"miner": MINER, "publish_rate_hz": 2.0}, env, work)
        mon = NodeProcess("lifetime_monitor", {"miner": MINER, "state_file": str(state)}, env, work, tag="monitor1")
        spin_until(ex, lambda: sub.get_publisher_count() == 1, 60, "the fatigue node's output")
        sim = NodeProcess("sim_node", {**SIM_PARAMS, "wait_for_subscribers": sim_wait(3, 2, True)}, env, work)
        with nodes_stopped(rec, fat, mon, sim):
            spin_until(ex, lambda: sim.proc.poll() is not None, 120, "the sim to finish")
            assert sim.wait() == 0, sim.log
            for p in (rec, fat, mon):
                p.proc.send_signal(2)
            spin_until(ex, lambda: all(p.proc.poll() is not None for p in (rec, fat, mon)), 60, "nodes to stop")
            for p in (rec, fat, mon):
                assert p.wait() == 0, p.log
    return {"env": env, "work": work, "mcap": rec_path, "state": state, "fatigue": fatigue_out,
            "logs": {p.name: p.log for p in (rec, fat, mon, sim)}}


def offline(path, *extra):
    """`flexrobot fatigue` on a file, as the user runs it (JSON output; a run MCAP: periodic by default)."""
    done = subprocess.run([sys.executable, "-m", "flexrobot_sim.cli", "fatigue", str(path), "--miner", MINER, "--json",
                           *extra],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return {p["name"]: p for p in json.loads(done.stdout)["points"]}


def test_recording_reads_back_with_both_readers_without_loss(live_run):
    n = decode_everything(live_run["mcap"])
    header, summary, msgs, meta = mcap_messages(live_run["mcap"])
    assert header.profile == "ros2" and n == sum(map(len, msgs.values()))
    assert set(msgs) == set(topics.SIM_TOPICS) | {topics.RUN_INFO, topics.ROBOT_DESCRIPTION}
    report = json.loads(meta["flexrobot.recorder"]["loss_report"])
    assert all(r["lost_messages"] == r["missing_samples"] == r["dds_lost"] == 0 for r in report.values())
    assert "no loss detected" in live_run["logs"]["recorder_node"]
    t = np.concatenate([cdr.decode_trajectory(d).t_ns for _, d in msgs[topics.STRESS]])
    assert t[0] == 0 and np.all(np.diff(t) == 1_000_000)          # every sample at 1 kHz, none lost
    t_task = float(meta[topics.META_RUN]["t_task_s"])
    assert t.size == round(t_task * 1000) + 1                       # the whole task, both ends
    from flexrobot_fatigue.material import load_materials

    assert meta[topics.META_POINTS] and set(meta[topics.META_POINTS].values()) <= set(load_materials())


def uncoloured(messages) -> list:
    """The MarkerArray messages [(log time, CDR bytes)] decoded, every colour taken out (rosbags)."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    frames = []
    for _, data in messages:
        frame = []
        for m in store.deserialize_cdr(bytes(data), "visualization_msgs/msg/MarkerArray").markers:
            frame.append((m.ns, m.id, m.type, m.action, m.header.stamp.sec, m.header.stamp.nanosec,
                          repr(m.pose), repr(m.scale), [repr(p) for p in m.points], m.text))
        frames.append(frame)
    return frames


def test_recording_equals_write_run_mcap(live_run, tmp_path):
    """sim_node + recorder_node and write_run_mcap: same topics, types, QoS metadata and bytes."""
    from flexrobot_sim.bag import write_run_mcap
    from flexrobot_sim.nodes.sim_node import CHUNK_S
    from flexrobot_sim.robot import load_robot
    from flexrobot_sim.simulate import simulate, stream

    robot = load_robot()
    chunks = list(stream(robot, chunk_s=CHUNK_S, cycles=1, rate_hz=1000.0))   # sim_node's defaults
    offline_path = tmp_path / "offline.mcap"
    write_run_mcap(offline_path, concat_results(chunks))
    _, s_live, live, m_live = mcap_messages(live_run["mcap"])
    _, s_off, off, m_off = mcap_messages(offline_path)
    # the live critical-point markers take the colour of the fatigue node's utilisation from whenever
    # it arrives; the offline file has no fatigue node: the marker frames agree but for the colours
    markers_live, markers_off = (uncoloured(m[topics.ARM_MARKERS]) for m in (live, off))
    assert len(markers_live) == len(markers_off) > 0 and markers_live == markers_off
    assert {t: [d for _, d in v] for t, v in live.items() if t != topics.ARM_MARKERS} == \
           {t: [d for _, d in v] for t, v in off.items() if t != topics.ARM_MARKERS}
    assert {t: [lt for lt, _ in v] for t, v in live.items() if t != topics.RUN_INFO} == \
           {t: [lt for lt, _ in v] for t, v in off.items() if t != topics.RUN_INFO}

    def channels(s):
        return {c.topic: (s.schemas[c.schema_id].name, s.schemas[c.schema_id].data, c.metadata)
                for c in s.channels.values()}

    assert channels(s_live) == channels(s_off)
    for name in (topics.META_RUN, topics.META_POINTS):
        assert m_live[name] == m_off[name]
    # the batch simulation gives the same topics, types and message counts
    whole = tmp_path / "simulate.mcap"
    write_run_mcap(whole, simulate(robot, cycles=1))
    _, s_whole, w, _ = mcap_messages(whole)
    assert {t: len(v) for t, v in w.items()} == {t: len(v) for t, v in live.items()}
    assert {k: v[0] for k, v in channels(s_whole).items()} == {k: v[0] for k, v in channels(s_live).items()}


def test_offline_equals_online(live_run, tmp_path):
    """Live fatigue_node == `flexrobot fatigue` == fatigue_node replay_file == player_node -> fatigue_node;
    and the lifetime monitor resumes its state for a second run (the player's)."""
    from trajectory_msgs.msg import JointTrajectory

    from flexrobot_fatigue import state_file
    from flexrobot_fatigue.accumulator import DamageAccumulator
    from flexrobot_fatigue.material import get_material
    from flexrobot_fatigue.nodes.lifetime_monitor import ServiceLife
    from flexrobot_fatigue.replay import read_stress_series

    assert live_run["fatigue"], live_run["logs"]["fatigue_node"]
    live = fatigue_values(live_run["fatigue"][-1])
    cli = offline(live_run["mcap"])
    assert set(live) == set(cli)
    assert any(v["damage"] > 0 for v in live.values())
    for p, v in live.items():
        assert rel_close(v["damage"], cli[p]["damage"]), p
        assert rel_close(math.degrees(v["critical_angle_rad"]), cli[p]["critical_angle_deg"])
        assert rel_close(v["t_task_s"], cli[p]["t_task_s"]) and rel_close(v["cycles"], cli[p]["cycles"])
        assert rel_close(v["lifetime_s"] / 3600, cli[p]["lifetime_h"])
        # sigma_a / sigma_D,a* on the critical plane, which colours the critical-point markers
        assert math.isfinite(v["utilisation"]) and (v["utilisation"] > 0) == (v["damage"] > 0), p

    # the monitor after one run holds exactly the history's damage (`--no-periodic`)
    history = offline(live_run["mcap"], "--no-periodic")
    life = ServiceLife(miner=MINER)
    life.restore(state_file.load_state(live_run["state"]))
    st = life.status()
    assert rel_close(st["damage_max"], max(v["damage"] for v in history.values()))
    assert st["runs"] == 1 and st["rejected"] == 0

    env = isolated_env()
    work = tmp_path
    replayed, played = [], []
    with ros_node(env) as (node, ex):
        sub = collect(node, topics.FATIGUE, JointTrajectory, played)
        fed = NodeProcess("fatigue_node", {"miner": MINER, "publish_rate_hz": 2.0}, env, work, tag="fed")
        mon = NodeProcess("lifetime_monitor", {"miner": MINER, "state_file": str(live_run["state"])}, env, work,
                          tag="monitor2")
        spin_until(ex, lambda: sub.get_publisher_count() == 1, 60, "the fatigue node's output")
        player = NodeProcess("player_node", {"bag": str(live_run["mcap"]), "rate": 0.0,
                                             "wait_for_subscribers": [f"{topics.STRESS}=2"]}, env, work)
        with nodes_stopped(fed, mon, player):
            spin_until(ex, lambda: player.proc.poll() is not None, 120, "the player to finish")
            assert player.wait() == 0, player.log
            for p in (fed, mon):
                p.proc.send_signal(2)
            spin_until(ex, lambda: all(p.proc.poll() is not None for p in (fed, mon)), 60, "nodes to stop")
            assert fed.wait() == 0 and mon.wait() == 0, fed.log + mon.log
        # fatigue_node reading the MCAP itself publishes the same outputs
        rep_sub = collect(node, topics.FATIGUE, JointTrajectory, replayed)
        played_n = len(played)
        rep = NodeProcess("fatigue_node", {"miner": MINER, "replay_file": str(live_run["mcap"]),
                                           "wait_for_subscribers": [f"{topics.FATIGUE}=1"]}, env, work, tag="replay")
        with nodes_stopped(rep):                    # it publishes its result once we listen, then exits
            assert rep.wait(120) == 0, rep.log
            spin_until(ex, lambda: len(replayed) >= 1, 60, "the replayed result")
        node.destroy_subscription(rep_sub)
    assert "resumed from" in mon.log
    for out in (played[:played_n], replayed):
        got = fatigue_values(out[-1])
        for p, v in live.items():
            assert rel_close(got[p]["damage"], v["damage"]), p
            assert rel_close(got[p]["lifetime_s"], v["lifetime_s"]), p

    # service life over two runs: the live run, then the player's (laid end to end, residues carried)
    series = read_stress_series(live_run["mcap"])
    life2 = ServiceLife(miner=MINER)
    life2.restore(state_file.load_state(live_run["state"]))
    assert life2.runs == 2 and life2.samples == 2 * series.t_s.size
    dt = float(series.t_s[1] - series.t_s[0])
    for j, p in enumerate(series.point_names):
        acc = DamageAccumulator(get_material(series.point_materials[p]), miner=MINER, name=p)
        acc.feed(series.t_s, series.sigma_pa[:, j], series.tau_pa[:, j])
        acc.feed(series.t_s[-1] + dt - series.t_s[0] + series.t_s, series.sigma_pa[:, j], series.tau_pa[:, j])
        assert rel_close(life2.accs[p].result().damage, acc.result().damage), p
        assert rel_close(life2.accs[p].t_task_s, acc.t_task_s)
