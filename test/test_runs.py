"""Explicit runs (issue 18, node side), through the real fatigue node and lifetime monitor on real
DDS: a run starts only with a run description on /flexrobot/run_info, a stress message of another
run id or stamped at or before the run's last sample is rejected and counted, and the monitor's
points come from the run description, never from a stray stress message. Also the monitor's
state file: a per-user default, checked at start (binary, a device, an unwritable directory)."""

import json
import os
import signal

import numpy as np
import pytest
from helpers import stress_series
from ros_helpers import NodeProcess, collect, fatigue_values, nodes_stopped, ros_node, spin_until

from flexrobot_common import cdr, topics
from flexrobot_fatigue import state_file

MINER = "elementary"
RUN_X = "0123456789abcdef"


def stress_msg(points, t, sigma, tau, run_id=""):
    values = np.stack([sigma, tau], axis=2).reshape(len(t), -1)
    return cdr.encode_trajectory(int(t[0]), topics.stress_channels(points), t - t[0], positions=values,
                                 frame_id=run_id)


def run_info_msg(points, run_id, *, final=False, material="S355") -> bytes:
    info = {"final": final, "run_id": run_id, "stress_points": list(points),
            topics.META_RUN: {"run_id": run_id}, topics.META_POINTS: {p: material for p in points}}
    return cdr.encode_string(json.dumps(info, sort_keys=True))


class Publishers:
    """The test's stress and run-info publishers; run info is sent and acknowledged before the
    stresses that follow it (depth 1, as the sim node publishes it)."""

    def __init__(self, node):
        from std_msgs.msg import String
        from trajectory_msgs.msg import JointTrajectory

        from flexrobot_common.ros_node import run_info_qos, stream_qos

        self.stress = node.create_publisher(JointTrajectory, topics.STRESS, stream_qos())
        self.info = node.create_publisher(String, topics.RUN_INFO, run_info_qos())

    def run_info(self, data: bytes) -> None:
        from rclpy.duration import Duration

        self.info.publish(data)
        assert self.info.wait_for_all_acked(Duration(seconds=30))

    def matched(self, n: int) -> bool:
        return self.stress.get_subscription_count() >= n and self.info.get_subscription_count() >= n


def reference(points, t_s, sigma, tau, material="S355"):
    from flexrobot_fatigue.accumulator import DamageAccumulator
    from flexrobot_fatigue.material import get_material

    accs = {}
    for j, p in enumerate(points):
        accs[p] = DamageAccumulator(get_material(material), miner=MINER, name=p)
        accs[p].feed(t_s, sigma[:, j], tau[:, j])
    return accs


def test_fatigue_node_runs_start_with_run_info_only(ros_env, tmp_path):
    """A stray copy of the first message at the end, and a message of another run id: rejected
    and counted, D that of the run. The same run info again: a new run (a file replayed twice),
    analysed from scratch."""
    from trajectory_msgs.msg import JointTrajectory

    points, t, sigma, tau = stress_series(n=600)
    blocks = [slice(k, k + 50) for k in range(0, 600, 50)]
    whole = reference(points, t * 1e-9, sigma, tau)
    half = reference(points, t[:300] * 1e-9, sigma[:300], tau[:300])
    out = []
    with ros_node(ros_env) as (node, ex):
        sub = collect(node, topics.FATIGUE, JointTrajectory, out)
        pubs = Publishers(node)
        fat = NodeProcess("fatigue_node", {"miner": MINER, "publish_rate_hz": 20.0}, ros_env, tmp_path)
        with nodes_stopped(fat):
            spin_until(ex, lambda: pubs.matched(1) and sub.get_publisher_count() >= 1, 60, "the fatigue node")
            pubs.run_info(run_info_msg(points, RUN_X))
            for b in blocks:
                pubs.stress.publish(stress_msg(points, t[b], sigma[b], tau[b], RUN_X))
            b0 = blocks[0]
            pubs.stress.publish(stress_msg(points, t[b0], sigma[b0], tau[b0], RUN_X))          # stray copy
            later = t[-50:] + 50_000_000
            pubs.stress.publish(stress_msg(points, later, sigma[-50:], tau[-50:], "fedcba9876543210"))
            span = (t[-1] - t[0]) * 1e-9

            def analysed(span_s):
                return lambda: out and abs(fatigue_values(out[-1])[points[0]]["t_task_s"] - span_s) < 1e-12

            spin_until(ex, analysed(span), 60, "the first run analysed")
            first = fatigue_values(out[-1])
            pubs.run_info(run_info_msg(points, RUN_X))          # the same run again: a new run
            for b in blocks[:6]:
                pubs.stress.publish(stress_msg(points, t[b], sigma[b], tau[b], RUN_X))
            spin_until(ex, analysed((t[299] - t[0]) * 1e-9), 60, "the second run analysed")
            second = fatigue_values(out[-1])
            assert fat.stop() == 0, fat.log
    for p in points:
        assert whole[p].result().damage > 0
        assert first[p]["damage"] == pytest.approx(whole[p].result().damage, rel=1e-12)
        assert second[p]["damage"] == pytest.approx(half[p].result().damage, rel=1e-12)
    assert fat.log.count("rejected stress message") == 2, fat.log
    assert "not after the last sample" in fat.log and "not of the current run" in fat.log
    assert fat.log.count(f"run {RUN_X} started") == 2
    assert "received 20 stress messages (2 rejected) and 2 run descriptions" in fat.log


def test_monitor_points_come_from_run_info_and_stray_messages_are_rejected(ros_env, tmp_path):
    """Issue 18: a message naming unknown points before the run info no longer poisons the
    service life; a stray stamp going back and another run's message are rejected (the service
    time does not grow); a second run info lays the next run end to end."""
    points, t, sigma, tau = stress_series(n=300)
    blocks = [slice(k, k + 50) for k in range(0, 300, 50)]
    state = tmp_path / "life.json"
    with ros_node(ros_env) as (node, ex):
        pubs = Publishers(node)
        mon = NodeProcess("lifetime_monitor", {"miner": MINER, "state_file": str(state)}, ros_env, tmp_path)
        with nodes_stopped(mon):
            spin_until(ex, lambda: pubs.matched(1), 60, "the monitor")
            pubs.stress.publish(stress_msg(["evil"], t[:50], sigma[:50, :1], tau[:50, :1]))
            pubs.run_info(run_info_msg(points, RUN_X))
            for b in blocks:
                pubs.stress.publish(stress_msg(points, t[b], sigma[b], tau[b], RUN_X))
            b0 = blocks[0]
            pubs.stress.publish(stress_msg(points, t[b0], sigma[b0], tau[b0], RUN_X))          # stray copy
            pubs.stress.publish(stress_msg(points, t[b0] + 10**9, sigma[b0], tau[b0], "fedcba9876543210"))
            spin_until(ex, lambda: state.exists() and state_file.load_state(state)["samples"] == 300, 60,
                       "the first run saved")
            pubs.run_info(run_info_msg(points, RUN_X))          # the same robot again: the next run
            for b in blocks:
                pubs.stress.publish(stress_msg(points, t[b], sigma[b], tau[b], RUN_X))
            spin_until(ex, lambda: state_file.load_state(state)["samples"] == 600, 60, "the second run saved")
            assert mon.stop() == 0, mon.log
    from flexrobot_fatigue.nodes.lifetime_monitor import ServiceLife

    life = ServiceLife(miner=MINER)
    life.restore(state_file.load_state(state))
    assert list(life.accs) == points and life.runs == 2 and life.rejected == 3
    # the service-time axis: run 2 follows run 1 by one sample period (dt = 1 ms)
    t1 = t * 1e-9
    t_service = np.concatenate([t1, (t1[-1] + (t1[1] - t1[0]) - t1[0]) + t1])
    ref = reference(points, t_service, np.vstack([sigma, sigma]), np.vstack([tau, tau]))
    for p in points:
        assert life.accs[p].to_state() == ref[p].to_state()
    status = life.status()
    assert status["service_time_s"] == pytest.approx(0.599, abs=1e-12) and status["damage_max"] > 0
    assert mon.log.count("rejected stress message") == 3, mon.log
    assert "stress message before any run info" in mon.log or "do not match the known points" in mon.log


def test_monitor_default_state_file_is_in_the_user_data_directory(ros_env, tmp_path):
    points, t, sigma, tau = stress_series(n=100)
    data, work = tmp_path / "data", tmp_path / "work"
    work.mkdir()
    env = {**ros_env, "FLEXROBOT_DATA_DIR": str(data)}
    with ros_node(env) as (node, ex):
        pubs = Publishers(node)
        mon = NodeProcess("lifetime_monitor", {"miner": MINER}, env, work)
        with nodes_stopped(mon):
            spin_until(ex, lambda: pubs.matched(1), 60, "the monitor")
            pubs.run_info(run_info_msg(points, RUN_X))
            pubs.stress.publish(stress_msg(points, t, sigma, tau, RUN_X))
            target = data / "lifetime_state.json"
            spin_until(ex, lambda: target.exists() and state_file.load_state(target)["samples"] == 100, 60,
                       "the saved state")
            assert mon.stop() == 0, mon.log
    assert f"new service life, state file {target}" in mon.log
    assert sorted(p.name for p in work.iterdir()) == ["lifetime_monitor.log", "lifetime_monitor.yaml"]


@pytest.mark.parametrize("case", ["binary", "device", "unwritable", "design_life"])
def test_monitor_refuses_a_bad_state_file_at_start(ros_env, tmp_path, case):
    """One error line and exit code 2 at start: a binary state file (was a UnicodeDecodeError),
    /dev/zero (was read until memory ran out), a directory where no file can be created (was a
    crash at the first save, losing the run), design_life_s < 0 (was accepted)."""
    params = {"miner": MINER, "state_file": str(tmp_path / "life.json")}
    if case == "binary":
        (tmp_path / "life.json").write_bytes(bytes(range(128, 256)) * 4)
        expected = "is not UTF-8 text"
    elif case == "device":
        params["state_file"] = "/dev/zero"
        expected = "is not a regular file"
    elif case == "unwritable":
        params["state_file"] = "/sys/flexrobot_life.json"       # (sysfs: no file can be created, even as root)
        expected = "cannot be written"
    else:
        params["design_life_s"] = -1.0
        expected = "design_life_s"
    mon = NodeProcess("lifetime_monitor", params, ros_env, tmp_path)
    with nodes_stopped(mon):
        try:
            rc = mon.wait(60)
        except Exception:
            mon.proc.send_signal(signal.SIGKILL)
            raise
    errors = [line for line in mon.log.splitlines() if line.startswith("[ERROR]")]
    assert rc == 2 and len(errors) == 1 and expected in errors[0], mon.log
    assert "Traceback" not in mon.log
    if case == "binary":
        assert (tmp_path / "life.json").read_bytes() == bytes(range(128, 256)) * 4      # untouched
    assert not os.path.exists("/sys/flexrobot_life.json")
