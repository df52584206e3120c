"""Node behaviour on real DDS, each node in its own process: malformed stresses are rejected, the
monitor's state survives kill -9, the recorder's file survives SIGTERM mid-run, and
`flexrobot launch` runs and stops the graph."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
from helpers import stress_series
from ros_helpers import (
    SIM_PARAMS,
    NodeProcess,
    collect,
    decode_everything,
    fatigue_values,
    launch_and_interrupt,
    mcap_messages,
    nodes_stopped,
    ros_node,
    sim_wait,
    spin_seconds,
    spin_until,
)

from flexrobot_common import cdr, topics
from flexrobot_fatigue import state_file
from flexrobot_sim import streams

MINER = "elementary"


def stress_bytes(points, t, sigma, tau, names=None, values=None):
    names = names or topics.stress_channels(points)
    if values is None:
        values = np.stack([sigma, tau], axis=2).reshape(len(t), -1)
    return cdr.encode_trajectory(int(t[0]), names, t - t[0], positions=values)


def announce_run(node, points, material="S355", readers=1):
    """Publish a run description (the sim node's start run info) and wait for its acknowledgement:
    a run starts only with one, and the monitor's points come from it."""
    from rclpy.duration import Duration
    from std_msgs.msg import String

    from flexrobot_common.ros_node import run_info_qos

    pub = node.create_publisher(String, topics.RUN_INFO, run_info_qos())
    info = {"final": False, "run_id": "", "stress_points": list(points),
            topics.META_POINTS: {p: material for p in points}}
    deadline = time.monotonic() + 60
    while pub.get_subscription_count() < readers and time.monotonic() < deadline:
        time.sleep(0.05)
    pub.publish(cdr.encode_string(json.dumps(info)))
    assert pub.wait_for_all_acked(Duration(seconds=30))
    return pub


def test_malformed_stress_messages_are_rejected_damage_untouched(ros_env, tmp_path):
    """NaN, wrong value count, unknown channel: rejected with a warning by the fatigue node and the
    monitor; their outputs (fatigue, lifetime, diagnostics) are those of the good messages alone."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    from trajectory_msgs.msg import JointTrajectory

    from flexrobot_common.ros_node import stream_qos
    from flexrobot_fatigue.accumulator import DamageAccumulator
    from flexrobot_fatigue.material import get_material
    from flexrobot_fatigue.nodes.fatigue_params import level_for
    from flexrobot_fatigue.nodes.lifetime_monitor import ServiceLife

    points, t, sigma, tau = stress_series()
    refs = {}
    for j, p in enumerate(points):                                  # the good messages only
        acc = DamageAccumulator(get_material("S355"), miner=MINER, name=p)
        acc.feed(t * 1e-9, sigma[:, j], tau[:, j])
        refs[p] = acc.result()
        assert refs[p].damage > 0
    d0 = refs[points[0]].damage
    warn, error = 0.5 * d0, 1.5 * d0                                # point 0 at WARN
    design_life_s = 2.0 * refs[points[0]].t_task_s                  # the monitor's life is design-limited
    good1, good2 = slice(0, 300), slice(300, 600)
    bad_values = np.stack([sigma[good2], tau[good2]], axis=2).reshape(300, -1).copy()
    bad_values[17, 2] = np.nan
    nan_msg = stress_bytes(points, t[good2], None, None, values=bad_values)
    short_msg = stress_bytes(points, t[good2], None, None, names=topics.stress_channels(points),
                             values=bad_values[:, :3] * 0 + 1.0)                    # 3 values, 4 channels
    unknown = stress_bytes(points, t[good2], sigma[good2], tau[good2],
                           names=["link1.root.c1.sigma", "link1.root.c1.tau", "link1.root.c2.sigma", "link1.root.c2.x"])
    state = tmp_path / "life.json"
    out, life_out, diag = [], [], []
    with ros_node(ros_env) as (node, ex):
        subs = [collect(node, topics.FATIGUE, JointTrajectory, out),
                collect(node, topics.LIFETIME, JointTrajectory, life_out),
                collect(node, topics.DIAGNOSTICS, DiagnosticArray, diag)]
        pub = node.create_publisher(JointTrajectory, topics.STRESS, stream_qos())
        fat = NodeProcess("fatigue_node", {"material": "S355", "miner": MINER, "publish_rate_hz": 20.0,
                                           "warn_consumed": warn, "error_consumed": error}, ros_env, tmp_path)
        mon = NodeProcess("lifetime_monitor", {"material": "S355", "miner": MINER, "state_file": str(state),
                                               "design_life_s": design_life_s}, ros_env, tmp_path)
        with nodes_stopped(fat, mon):
            spin_until(ex, lambda: pub.get_subscription_count() >= 2 and [s.get_publisher_count() for s in subs]
                       == [1, 1, 2], 60, "the fatigue node and monitor")
            announce_run(node, points, readers=2)
            for data in (stress_bytes(points, t[good1], sigma[good1], tau[good1]), nan_msg, short_msg, unknown,
                         stress_bytes(points, t[good2], sigma[good2], tau[good2])):
                pub.publish(data)
            spin_until(ex, lambda: out and fatigue_values(out[-1])[points[0]]["t_task_s"] > 0.5, 60,
                       "the fatigue output of both good messages")
            for p in (fat, mon):
                assert p.stop() == 0, p.log
            spin_until(ex, lambda: life_out and cdr.decode_trajectory(life_out[-1]).positions[0, 2] > 0.5, 30,
                       "the lifetime output of both good messages")
            spin_seconds(ex, 0.5)              # the nodes are gone: whatever they sent has arrived
    for p in (fat, mon):
        assert p.log.count("rejected stress message") == 3, p.log
    assert "non-finite" in fat.log and "values for 4 channels" in fat.log and "unknown stress channel" in fat.log
    life = ServiceLife(miner=MINER)
    life.restore(state_file.load_state(state))
    assert life.samples == 600 and life.rejected == 3
    got = fatigue_values(out[-1])
    for p in points:
        assert abs(got[p]["damage"] - refs[p].damage) <= 1e-12 * refs[p].damage
        assert abs(life.accs[p].result().damage - refs[p].damage) <= 1e-12 * refs[p].damage

    # lifetime: consumed = service / min(fatigue life, design life), remaining = that life - service
    lt = cdr.decode_trajectory(life_out[-1])
    values = dict(zip(lt.joint_names, lt.positions[0], strict=True))
    service, d_max = refs[points[0]].t_task_s, max(r.damage for r in refs.values())
    usable = min(service / d_max, design_life_s)
    assert abs(values["damage_max"] - d_max) <= 1e-12 * d_max
    assert abs(values["service_time_s"] - service) <= 1e-12 * service
    assert abs(values["consumed_fraction"] - service / usable) <= 1e-12
    assert abs(values["remaining_life_s"] - (usable - service)) <= 1e-9 * usable

    # diagnostics: one status per point from the fatigue node, levels from its thresholds
    arrays = [deserialize_message(d, DiagnosticArray) for d in diag]
    last = {s.name: s for a in arrays for s in a.status}
    for p in points:
        st = last[f"flexrobot/fatigue/{p}"]
        assert st.level == bytes([level_for(refs[p].damage, warn, error)])
        assert float({kv.key: kv.value for kv in st.values}["damage"]) == got[p]["damage"]
    assert last[f"flexrobot/fatigue/{points[0]}"].level == b"\x01"
    assert last["flexrobot/lifetime"].level == bytes([level_for(service / usable, 0.8, 1.0)])


def test_monitor_state_survives_kill_9(ros_env, tmp_path):
    """kill -9 mid-stream: the file holds a consistent prefix of the stream, and a restart resumes it."""
    from trajectory_msgs.msg import JointTrajectory

    from flexrobot_common.ros_node import stream_qos
    from flexrobot_fatigue.accumulator import DamageAccumulator
    from flexrobot_fatigue.material import get_material
    from flexrobot_fatigue.nodes.lifetime_monitor import ServiceLife

    points, t, sigma, tau = stress_series(n=3000)
    state = tmp_path / "life.json"
    with ros_node(ros_env) as (node, ex):
        pub = node.create_publisher(JointTrajectory, topics.STRESS, stream_qos())
        mon = NodeProcess("lifetime_monitor", {"material": "S355", "miner": MINER, "state_file": str(state)},
                          ros_env, tmp_path, tag="monitor_a")
        with nodes_stopped(mon):
            spin_until(ex, lambda: pub.get_subscription_count() >= 1, 60, "the monitor")
            info = announce_run(node, points)
            old_gids = {bytes(i.endpoint_gid) for i in node.get_subscriptions_info_by_topic(topics.STRESS)}
            sent = 0
            for k in range(0, 3000, 50):              # 60 messages at ~200 Hz, killed in the middle
                pub.publish(stress_bytes(points, t[k:k + 50], sigma[k:k + 50], tau[k:k + 50]))
                sent += 1
                if sent == 30:
                    spin_until(ex, lambda: state.exists(), 30, "a first saved state")
                    mon.proc.send_signal(signal.SIGKILL)
                    break
                ex.spin_once(timeout_sec=0.005)
            mon.wait(30)
        saved = state_file.load_state(state)               # valid: a complete document
        life = ServiceLife(miner=MINER)
        life.restore(saved)
        k = life.samples
        assert 0 < k <= 1500 and k % 50 == 0
        for j, p in enumerate(points):                     # exactly the first k samples, nothing half-done
            acc = DamageAccumulator(get_material("S355"), miner=MINER, name=p)
            acc.feed(t[:k] * 1e-9, sigma[:k, j], tau[:k, j])
            assert life.accs[p].to_state() == acc.to_state()

        # restarted, it resumes the same run where the file left off and carries on (no run info
        # this time: a latched one would start a new run; the stresses wait run_info_timeout_s)
        node.destroy_publisher(info)
        mon2 = NodeProcess("lifetime_monitor", {"material": "S355", "miner": MINER, "state_file": str(state),
                                                "run_info_timeout_s": 0.5},
                           ros_env, tmp_path, tag="monitor_b")
        with nodes_stopped(mon2):
            def restarted_matched():   # the killed reader lingers in DDS until its lease expires
                infos = node.get_subscriptions_info_by_topic(topics.STRESS)
                return any(bytes(i.endpoint_gid) not in old_gids for i in infos) and \
                    pub.get_subscription_count() >= len(infos)

            spin_until(ex, restarted_matched, 60, "the restarted monitor")
            for k0 in range(k, 3000, 50):
                pub.publish(stress_bytes(points, t[k0:k0 + 50], sigma[k0:k0 + 50], tau[k0:k0 + 50]))
            spin_until(ex, lambda: state_file.load_state(state)["samples"] == 3000, 60, "the rest of the stream")
            assert mon2.stop() == 0, mon2.log
        assert "resumed from" in mon2.log
        done = ServiceLife(miner=MINER)
        done.restore(state_file.load_state(state))
        assert done.runs == 1 and done.samples == 3000
        for j, p in enumerate(points):
            acc = DamageAccumulator(get_material("S355"), miner=MINER, name=p)
            acc.feed(t * 1e-9, sigma[:, j], tau[:, j])
            assert done.accs[p].to_state() == acc.to_state()


def test_recorder_sigterm_mid_run_leaves_a_readable_file(ros_env, tmp_path):
    out = tmp_path / "cut.mcap"
    rec = NodeProcess("recorder_node", {"output": str(out)}, ros_env, tmp_path)
    sim = NodeProcess("sim_node", {**SIM_PARAMS, "real_time_factor": 1.0, "cycles": 0,
                                   "wait_for_subscribers": sim_wait(1, 1, True)}, ros_env, tmp_path)
    with nodes_stopped(rec, sim):
        sim.wait_for_log("simulating", 120)
        time.sleep(1.5)
        assert rec.stop(signal.SIGTERM) == 0, rec.log
        assert sim.proc.poll() is None                  # the sim keeps running: a mid-run stop
        assert sim.stop(signal.SIGINT) == 0, sim.log
    assert "SIGTERM: draining and closing" in rec.log
    n = decode_everything(out)
    _, summary, msgs, meta = mcap_messages(out)
    assert n > 100 and summary.statistics.message_count == n and "rosbag2" in meta
    assert len(msgs[topics.STRESS]) >= 10


def test_launch_runs_the_graph_and_stops_when_the_sim_finishes(ros_env, tmp_path):
    """The shipped config/nodes.yaml (one cycle in real time) loads in every node."""
    out = tmp_path / "run.mcap"
    done = subprocess.run([sys.executable, "-m", "flexrobot_sim.cli", "launch", "--record", str(out)],
                          env=ros_env, capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    for name in ("sim_node", "fatigue_node", "lifetime_monitor", "recorder_node", "launch"):
        assert any(line.startswith(f"[{name}] ") for line in lines), name
    assert "sim_node finished (exit 0)" in done.stdout and "no loss detected" in done.stdout
    assert "real-time factor 1, " in done.stdout
    n_messages = decode_everything(out)
    _, _, msgs, _ = mcap_messages(out)
    samples = sum(cdr.decode_trajectory(d).offsets_ns.size for _, d in msgs[topics.STRESS])
    batches = -(-samples // streams.DEFAULT_BATCH)          # nodes.yaml keeps the default batch size
    assert samples > 3000 and len(msgs[topics.STRESS]) == batches       # the whole 3.17 s cycle at 1 kHz
    assert n_messages >= 10 * batches                       # per batch: 7 trajectories, 2 joint states, /clock
    assert not (tmp_path / "lifetime_state.json").exists()              # nothing lands in the cwd
    state = state_file.load_state(tmp_path / "data" / "lifetime_state.json")   # launch: the data dir
    assert state["samples"] == samples                                   # the monitor saw every sample


def test_launch_ctrl_c_stops_every_node_cleanly(ros_env, tmp_path):
    params = tmp_path / "nodes.yaml"
    params.write_text(json.dumps({
        "sim_node": {"ros__parameters": {"real_time_factor": 1.0, "cycles": 0}},
        "lifetime_monitor": {"ros__parameters": {"state_file": str(tmp_path / "life.json")}}}))
    out = tmp_path / "run.mcap"
    code, text = launch_and_interrupt(["--params", str(params), "--record", str(out)], ros_env)
    assert code == 0, text
    assert "Ctrl-C: stopping the graph" in text
    for what in ("[recorder_node]", "closed"), ("[lifetime_monitor]", "stopped"), ("[fatigue_node]", "final"):
        assert any(what[0] in line and what[1] in line for line in text.splitlines()), what
    assert decode_everything(out) > 0


def test_state_file_round_trip_and_damage_detection(tmp_path):
    from flexrobot_common.errors import UserError

    path = tmp_path / "sub" / "state.json"
    assert state_file.load_state(path) is None
    state = {"x": [1.5, float("inf")], "residue": ["0x1.8p+1"], "n": 3}
    state_file.save_state(path, state)
    assert state_file.load_state(path) == state
    path.write_text(path.read_text().replace('"n":3', '"n":4'))        # an edit the checksum catches
    try:
        state_file.load_state(path)
        raise AssertionError("damaged state accepted")
    except UserError as exc:
        assert "damaged" in str(exc)


WRITER = """
import sys
from flexrobot_fatigue import state_file
k = 0
while True:
    k += 1
    state_file.save_state(sys.argv[1], {"k": k, "pad": "x" * (k % 5000)})
    print(k, flush=True)
"""


def test_state_file_is_never_torn_by_kill_9(tmp_path):
    """A writer killed at arbitrary moments leaves the last completed document, never a mix."""
    path = tmp_path / "state.json"
    for delay in (0.05, 0.11, 0.17, 0.23, 0.31):
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
        first = int(proc.stdout.readline())                 # at least one save completed
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        done = [first] + [int(x) for x in proc.stdout.read().split()]
        proc.wait()
        state = state_file.load_state(path)
        assert state["pad"] == "x" * (state["k"] % 5000)
        assert done[-1] <= state["k"] <= done[-1] + 1        # the last reported save, or the one in flight
