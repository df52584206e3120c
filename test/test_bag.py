"""The rosbag2-compatible MCAP writer and the CDR codec, without DDS: files read back with
mcap-ros2-support and with rosbags (an independent reader), values against the signals written."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from flexrobot_common import cdr, mcap_writer, topics
from flexrobot_common.errors import UserError
from flexrobot_sim import bag, streams

RATE = 1000.0


def analytic_result(n=1234, cycles=2):
    """A SimResult-shaped run made of closed-form signals (sines of known amplitude)."""
    t = np.arange(n) / RATE
    w = 2 * np.pi * 1.5
    q = np.sin(w * t)[:, None] * np.arange(1, 4)
    pts = ["link1.root.c1", "link1.root.c2", "link2.root.c1"]
    r = SimpleNamespace(
        t_s=t, joint_names=["base", "shoulder", "elbow"],
        q_M_rad=q, dq_M_rad_s=2 * q, q_A_rad=0.99 * q, dq_A_rad_s=1.9 * q,
        q_d_rad=1.01 * q, dq_d_rad_s=2.1 * q, ddq_d_rad_s2=3 * q, tau_motor_nm=10 * q, tau_gear_nm=9 * q,
        elastic_names=["link1.v1", "link1.w1", "link2.v1", "link2.theta1"],
        q_e=1e-3 * np.cos(w * t)[:, None] * np.arange(1, 5), dq_e=np.sin(w * t)[:, None] * np.ones(4),
        ee_desired_m=np.c_[np.cos(t), np.sin(t), t],
        section_load_names=[f"link1.root.{c}" for c in ("N", "Qy", "Qz", "Mx", "My", "Mz")],
        section_loads=np.sin(w * t)[:, None] * np.arange(6),
        stress_point_names=pts,
        sigma_pa=1e8 * np.sin(w * t)[:, None] * np.array([1.0, 0.8, 0.5]) + 2e7,
        tau_pa=3e7 * np.cos(2 * w * t)[:, None] * np.array([1.0, 1.1, 0.3]),
        point_materials={p: "S355" for p in pts}, mass_kg=12.5, t_task_s=float(t[-1]),
        cycle_end_s=[float(t[-1]) * (k + 1) / cycles for k in range(cycles)], robot_yaml="name: analytic\n")
    r.ee_actual_m = r.ee_desired_m + 1e-3 * np.sin(w * t)[:, None]
    r.ee_error_m = r.ee_desired_m - r.ee_actual_m
    r.J_osc_m = float(np.linalg.norm(r.ee_error_m, axis=1).max())
    return r


def read_mcap(path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        header = reader.get_header()
        decoded = [(ch.topic, msg.log_time, dec) for _s, ch, msg, dec in reader.iter_decoded_messages()]
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return header, summary, decoded, meta


def rosbags_messages(path):
    """Every message decoded by rosbags with the types built from the file's own schemas."""
    store = get_typestore(Stores.EMPTY)
    out = []
    with Reader(Path(path)) as rd:
        for c in rd.connections:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        conns = {c.topic: c for c in rd.connections}
        for c, t, raw in rd.messages():
            out.append((c.topic, t, store.deserialize_cdr(raw, c.msgtype)))
    return out, conns


def test_message_definition_is_rosbag2_concatenation():
    text = mcap_writer.message_definition("trajectory_msgs/msg/JointTrajectory")
    share = Path(mcap_writer._interface_file("trajectory_msgs/msg/JointTrajectory", ".msg")).parent.parent.parent
    parts = text.split("\n" + "=" * 80 + "\n")
    assert parts[0] == (share / "trajectory_msgs/msg/JointTrajectory.msg").read_text()
    names = [p.split("\n", 1)[0] for p in parts[1:]]
    # every dependency once, depth first in sorted order (rosbag2's std::set), named as in the field
    assert names == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time",
                     "MSG: trajectory_msgs/JointTrajectoryPoint", "MSG: builtin_interfaces/Duration"]
    for part, name in zip(parts[1:], names, strict=True):
        pkg, typ = name[5:].split("/")
        assert part.split("\n", 1)[1] == (share / pkg / "msg" / f"{typ}.msg").read_text()
    types = get_types_from_msg(text, "trajectory_msgs/msg/JointTrajectory")
    assert {"trajectory_msgs/msg/JointTrajectoryPoint", "builtin_interfaces/msg/Duration"} <= set(types)


def test_unknown_type_is_a_user_error():
    with pytest.raises(UserError, match="no_such_msgs"):
        mcap_writer.message_definition("no_such_msgs/msg/Thing")


def test_write_run_mcap_reads_back_with_both_readers(tmp_path):
    res = analytic_result()
    out = tmp_path / "run.mcap"
    bag.write_run_mcap(out, res)
    header, summary, decoded, meta = read_mcap(out)
    assert header.profile == "ros2"
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
    by_topic = {c.topic: c for c in summary.channels.values()}
    assert set(by_topic) == set(streams.published_topics())
    for topic, ch in by_topic.items():
        schema = summary.schemas[ch.schema_id]
        assert schema.name == streams.published_topics()[topic]
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
        qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert qos[0]["reliability"] == "reliable"
        assert qos[0]["durability"] == ("transient_local" if topic == topics.RUN_INFO else "volatile")

    n_batches = -(-res.t_s.size // streams.DEFAULT_BATCH)
    # a channel with no message (markers of a result without a robot description) has no count entry
    counts = {t: summary.statistics.channel_message_counts.get(c.id, 0) for t, c in by_topic.items()}
    assert counts[topics.ARM_MARKERS] == 0
    for topic in streams.TRAJECTORY_STREAMS:
        assert counts[topic] == n_batches
    assert counts[topics.CLOCK] == counts[topics.JOINT_STATES] == n_batches
    assert counts[topics.TASK_CYCLE] == len(res.cycle_end_s)
    assert counts[topics.RUN_INFO] == 2

    # the stress stream: every sample, exact ns times, the sigma/tau pairs per point
    stress = [m for t, _, m in decoded if t == topics.STRESS]
    assert list(stress[0].joint_names) == topics.stress_channels(res.stress_point_names)
    t_ns = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec + p.time_from_start.sec * 10**9
                     + p.time_from_start.nanosec for m in stress for p in m.points])
    assert np.array_equal(t_ns, np.rint(res.t_s * 1e9).astype(np.int64))
    values = np.array([p.positions for m in stress for p in m.points])
    assert np.array_equal(values[:, 0::2], res.sigma_pa) and np.array_equal(values[:, 1::2], res.tau_pa)
    ee = np.array([p.positions for t, _, m in decoded if t == topics.END_EFFECTOR for p in m.points])
    assert np.allclose(ee[:, 9], np.linalg.norm(res.ee_error_m, axis=1), rtol=0, atol=1e-15)
    cycles = [m for t, _, m in decoded if t == topics.TASK_CYCLE]
    assert [c.frame_id for c in cycles] == ["0", "1"]
    assert [c.stamp.sec + c.stamp.nanosec * 1e-9 for c in cycles] == pytest.approx(res.cycle_end_s, abs=1e-9)

    assert meta[topics.META_POINTS] == res.point_materials
    assert float(meta[topics.META_RUN]["J_osc_m"]) == res.J_osc_m
    rosbag2 = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
    assert rosbag2["version"] == 9 and rosbag2["storage_identifier"] == "mcap"
    assert rosbag2["message_count"] == len(decoded)
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in rosbag2["topics_with_message_count"]} == counts

    # rosbags: an independent reader with a strict CDR size check
    msgs, conns = rosbags_messages(out)
    assert len(msgs) == len(decoded)
    assert conns[topics.STRESS].ext.offered_qos_profiles[0].reliability.name == "RELIABLE"
    rb_stress = [m for t, _, m in msgs if t == topics.STRESS]
    assert np.array_equal(np.array([p.positions for m in rb_stress for p in m.points]), values)


def test_batches_continue_across_chunks():
    """Chunked encoding (as sim_node does) gives the messages of the whole result, byte for byte."""
    res = analytic_result(n=777)
    whole = streams.SimStreamEncoder.from_result(res, batch_size=40).encode(res, final=True)
    enc = streams.SimStreamEncoder.from_result(res, batch_size=40)
    parts = []
    for lo, hi in ((0, 33), (33, 100), (100, 101), (101, 777)):
        chunk = SimpleNamespace(**{k: (v[lo:hi] if isinstance(v, np.ndarray) else v) for k, v in vars(res).items()})
        chunk.cycle_end_s = [e for e in res.cycle_end_s if res.t_s[lo] <= e <= res.t_s[hi - 1]]
        parts += enc.encode(chunk)
    parts += enc.encode(None, final=True)
    assert [(m.topic, m.log_time_ns, m.data) for m in parts] == [(m.topic, m.log_time_ns, m.data) for m in whole]


def test_qos_yaml_is_what_rosbags_parses():
    from rosbags.rosbag2.metadata import parse_qos

    text = mcap_writer.qos_yaml([mcap_writer.SIM_PUBLISHER_QOS, {"durability": "transient_local"}])
    parsed = parse_qos(text)
    assert [q.durability.name for q in parsed] == ["VOLATILE", "TRANSIENT_LOCAL"]
    assert parsed[0].deadline.sec == 9223372036 and parsed[0].deadline.nsec == 854775807


def test_unclosed_writer_leaves_an_mcap_the_replay_reads_as_truncated(tmp_path):
    from flexrobot_fatigue.replay import read_stress_series

    res = analytic_result(n=400)
    out = tmp_path / "cut.mcap"
    w = mcap_writer.Ros2McapWriter(out)
    w.add_topic(topics.STRESS, "trajectory_msgs/msg/JointTrajectory")
    for m in streams.SimStreamEncoder.from_result(res).encode(res, final=True):
        if m.topic == topics.STRESS:
            w.write(m.topic, m.data, m.log_time_ns)
    w.flush()                                      # what a hard kill leaves behind: chunks, no summary
    series = read_stress_series(out, allow_truncated=True)
    assert series.truncated and np.array_equal(series.sigma_pa, res.sigma_pa)


# --- the CDR codec ----------------------------------------------------------------------------

_store = get_typestore(Stores.ROS2_JAZZY)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(0, 7), counts=st.lists(st.integers(0, 5), min_size=4, max_size=4),
       frame=st.text(alphabet="abc", max_size=5), stamp=st.integers(0, 2**40), seed=st.integers(0, 2**31))
def test_trajectory_codec_matches_rosbags(n, counts, frame, stamp, seed):
    rng = np.random.default_rng(seed)
    names = [f"c{i}" for i in range(max(counts))]
    offsets = np.sort(rng.integers(0, 5 * 10**9, n))
    fields = [rng.standard_normal((n, c)) if c else None for c in counts]
    data = cdr.encode_trajectory(stamp, names, offsets, positions=fields[0], velocities=fields[1],
                                 accelerations=fields[2], effort=fields[3], frame_id=frame)
    msg = _store.deserialize_cdr(data, "trajectory_msgs/msg/JointTrajectory")   # strict size check
    assert _store.serialize_cdr(msg, "trajectory_msgs/msg/JointTrajectory").tobytes() == data
    assert msg.header.frame_id == frame and list(msg.joint_names) == names
    assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp
    back = cdr.decode_trajectory(data)
    assert np.array_equal(back.offsets_ns, offsets)
    for f, a in zip(cdr.TRAJECTORY_FIELDS, fields, strict=True):
        got = getattr(back, f)
        assert got.shape == (n, 0 if a is None or n == 0 else a.shape[1])   # no points: no widths
        if a is not None and n:
            assert np.array_equal(got, a)
            assert all(np.array_equal(getattr(p, f), a[i]) for i, p in enumerate(msg.points))


def test_decoder_rejects_irregular_and_truncated_points():
    good = cdr.encode_trajectory(0, ["a", "b"], [0, 1], positions=np.ones((2, 2)))
    P = _store.types["trajectory_msgs/msg/JointTrajectoryPoint"]
    msg = _store.deserialize_cdr(good, "trajectory_msgs/msg/JointTrajectory")
    msg.points[1] = P(positions=np.ones(3), velocities=np.empty(0), accelerations=np.empty(0),
                      effort=np.empty(0), time_from_start=msg.points[1].time_from_start)
    irregular = _store.serialize_cdr(msg, "trajectory_msgs/msg/JointTrajectory").tobytes()
    with pytest.raises(ValueError, match="irregular|other field lengths"):
        cdr.decode_trajectory(irregular)
    with pytest.raises(ValueError):
        cdr.decode_trajectory(good[:-3])


def test_recorder_loss_checks_count_exactly_what_is_dropped():
    """The recorder's loss detection (TopicStats) on the encoded streams of a run: a dropped
    stress batch is counted in samples, a dropped batch of another stamped stream in messages,
    a complete stream reports nothing, and a restarted run (time going back) is no loss."""
    from flexrobot_sim.nodes.recorder_node import TopicStats

    res = analytic_result(n=1000)
    msgs = streams.SimStreamEncoder.from_result(res, batch_size=100).encode(res, final=True)
    by_topic = {t: [m.data for m in msgs if m.topic == t] for t in (topics.STRESS, topics.LINK_JOINTS)}
    assert len(by_topic[topics.STRESS]) == 10

    def run(topic, data, *, samples):
        st = TopicStats(streams.published_topics()[topic], samples=samples)
        warnings = [st.check_samples(cdr.decode_trajectory(d).t_ns) if samples else
                    st.check_stamp(cdr.leading_stamp_ns(d)) for d in data]
        return st.report(), [w for w in warnings if w]

    whole, warnings = run(topics.STRESS, by_topic[topics.STRESS], samples=True)
    assert (whole["sample_gaps"], whole["missing_samples"], warnings) == (0, 0, [])
    stress = by_topic[topics.STRESS]
    gap, warnings = run(topics.STRESS, stress[:3] + stress[4:], samples=True)
    assert (gap["sample_gaps"], gap["missing_samples"]) == (1, 100)
    assert warnings == ["100 sample(s) missing between t = 0.299000 s and 0.400000 s"]
    joints = by_topic[topics.LINK_JOINTS]
    lost, warnings = run(topics.LINK_JOINTS, joints[:5] + joints[7:], samples=False)
    assert lost["lost_messages"] == 2 and len(warnings) == 1
    restarted, warnings = run(topics.LINK_JOINTS, joints[:4] + joints, samples=False)
    assert restarted["lost_messages"] == 0 and warnings == []
