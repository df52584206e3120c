"""The CDR bytes flexrobot writes (cdr.py, for sim_node, write_run_mcap and the outputs) equal the
bytes a raw DDS subscription receives from a typed rclpy publisher of the same message (but for
the alignment padding, which the typed serializer leaves uninitialised)."""

import json
import subprocess
import sys
import textwrap

import numpy as np
from ros_helpers import collect, ros_node, spin_until
from rosbags.typesys import Stores, get_typestore

from flexrobot_common import cdr, mcap_writer

PUBLISHER = textwrap.dedent("""
    import json, sys, time
    import rclpy
    from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy
    from rclpy.duration import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from sensor_msgs.msg import JointState
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Header, String
    cases = json.load(open(sys.argv[1]))
    rclpy.init()
    node = rclpy.create_node("typed_publisher")
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    types = {"JointTrajectory": JointTrajectory, "JointState": JointState, "Clock": Clock, "Header": Header,
             "String": String}
    pubs = {k: node.create_publisher(t, "/cdr/" + k, qos) for k, t in types.items()}
    deadline = time.monotonic() + 30
    while any(p.get_subscription_count() == 0 for p in pubs.values()) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    def stamp(h, ns):
        h.sec, h.nanosec = divmod(ns, 10**9)
    for c in cases:
        kind = c["kind"]
        m = types[kind]()
        if kind == "JointTrajectory":
            stamp(m.header.stamp, c["stamp"]); m.header.frame_id = c["frame"]; m.joint_names = c["names"]
            for i, off in enumerate(c["offsets"]):
                p = JointTrajectoryPoint()
                for f, rows in c["fields"].items():
                    setattr(p, f, rows[i])
                stamp(p.time_from_start, off)
                m.points.append(p)
        elif kind == "JointState":
            stamp(m.header.stamp, c["stamp"]); m.name = c["names"]
            m.position, m.velocity, m.effort = c["position"], c["velocity"], c["effort"]
        elif kind == "Clock":
            stamp(m.clock, c["stamp"])
        elif kind == "Header":
            stamp(m.stamp, c["stamp"]); m.frame_id = c["frame"]
        else:
            m.data = c["text"]
        pubs[kind].publish(m)
    for p in pubs.values():
        p.wait_for_all_acked(Duration(seconds=20))
    node.destroy_node()
    rclpy.shutdown()
""")


def make_cases():
    rng = np.random.default_rng(7)
    cases, expected = [], []
    for n in (1, 2, 3, 50):
        for counts in ((16, 0, 0, 0), (3, 3, 0, 3), (3, 3, 3, 0), (1, 0, 0, 1), (0, 2, 0, 0), (5, 5, 5, 5)):
            for frame in ("", "ab", "abcde"):
                names = [f"p{i}.sigma" for i in range(max(counts))]
                stamp = int(rng.integers(0, 10**12))
                offsets = np.sort(rng.integers(0, 3 * 10**9, n))
                fields = {f: rng.standard_normal((n, c)) for f, c in zip(cdr.TRAJECTORY_FIELDS, counts, strict=True) if c}
                cases.append({"kind": "JointTrajectory", "stamp": stamp, "frame": frame, "names": names,
                              "offsets": offsets.tolist(), "fields": {f: a.tolist() for f, a in fields.items()}})
                expected.append(cdr.encode_trajectory(stamp, names, offsets, frame_id=frame, **fields))
    for k in range(4):
        names = ["base", "shoulder", "elbow"][: k + 1]
        pos, vel, eff = (rng.standard_normal(len(names)).tolist() for _ in range(3))
        if k == 2:
            vel = []
        cases.append({"kind": "JointState", "stamp": 10**9 * k + 7, "names": names, "position": pos,
                      "velocity": vel, "effort": eff})
        expected.append(cdr.encode_joint_state(10**9 * k + 7, names, pos, vel, eff))
    for ns, frame in ((0, "0"), (2_700_000_000, "12"), (5, "")):
        cases.append({"kind": "Header", "stamp": ns, "frame": frame})
        expected.append(cdr.encode_header(ns, frame))
        cases.append({"kind": "Clock", "stamp": ns})
        expected.append(cdr.encode_clock(ns))
    for text in ("", "{}", json.dumps({"flexrobot.points": {"link1.root.c1": "S355"}})):
        cases.append({"kind": "String", "text": text})
        expected.append(cdr.encode_string(text))
    return cases, expected


def test_encoders_equal_wire_bytes_of_typed_publisher(ros_env, tmp_path):
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header, String
    from trajectory_msgs.msg import JointTrajectory

    cases, expected = make_cases()
    spec = tmp_path / "cases.json"
    spec.write_text(json.dumps(cases))
    types = {"JointTrajectory": JointTrajectory, "JointState": JointState, "Clock": Clock, "Header": Header,
             "String": String}
    got = {k: [] for k in types}
    with ros_node(ros_env) as (node, ex):
        for k, t in types.items():
            collect(node, f"/cdr/{k}", t, got[k])
        pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(spec)], env=ros_env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            spin_until(ex, lambda: sum(map(len, got.values())) == len(cases), 60, "all typed messages")
            # the type hashes the graph announces are those mcap_writer.py writes into the channel metadata
            for k in types:
                info = node.get_publishers_info_by_topic(f"/cdr/{k}")
                assert info, k
                assert str(info[0].topic_type_hash) == mcap_writer.type_hash(info[0].topic_type)
        finally:
            out, err = pub.communicate(timeout=60)
        assert pub.returncode == 0, err
    # The typed publisher's serializer leaves its alignment padding uninitialised (bytes of earlier
    # messages show up there), so the wire bytes are compared as rosbags re-serializes them
    # (padding zeroed, every value and length kept; it leaves out the final padding to a multiple
    # of 4, which the wire has), and their lengths directly.
    store = get_typestore(Stores.ROS2_JAZZY)
    seen = {k: iter(v) for k, v in got.items()}
    for case, mine in zip(cases, expected, strict=True):
        wire = next(seen[case["kind"]])
        type_name = types[case["kind"]].__module__.split(".")[0] + "/msg/" + case["kind"]
        canonical = bytes(store.serialize_cdr(store.deserialize_cdr(bytes(wire), type_name), type_name))
        assert len(wire) == len(mine) and canonical.ljust(len(wire), b"\0") == mine, (case, wire.hex(), mine.hex())


def _decoded(data, *, cold: bool = False):
    """decode_trajectory's outcome as comparable values (or the error's type and text); cold:
    with the caches of recently seen names blocks and point layouts emptied first."""
    if cold:
        cdr._names_seen.clear()
        cdr._counts_seen.clear()
    try:
        tr = cdr.decode_trajectory(data)
    except ValueError as exc:
        return type(exc).__name__, str(exc)
    arrays = [getattr(tr, f) for f in ("offsets_ns", *cdr.TRAJECTORY_FIELDS)]
    return tr.stamp_ns, tr.frame_id, tr.joint_names, [(a.dtype.str, a.shape, a.tobytes()) for a in arrays]


def test_decode_inverts_encode():
    cases, expected = make_cases()
    for case, data in zip(cases, expected, strict=True):
        if case["kind"] != "JointTrajectory":
            continue
        tr = cdr.decode_trajectory(data)
        n = len(case["offsets"])
        assert (tr.stamp_ns, tr.frame_id, tr.joint_names) == (case["stamp"], case["frame"], case["names"])
        np.testing.assert_array_equal(tr.offsets_ns, case["offsets"])
        for f in cdr.TRAJECTORY_FIELDS:
            want = np.array(case["fields"].get(f, np.empty((n, 0))), dtype=float).reshape(n, -1)
            np.testing.assert_array_equal(getattr(tr, f), want)


def test_decode_with_repeated_names_equals_a_fresh_parse(monkeypatch):
    """The caches of recent names blocks and point layouts change nothing: messages whose names
    change, share a prefix with the cached ones, are a prefix of them, or sit at another offset
    (frame_id), and truncated or corrupted copies decode (or fail) exactly as with empty caches."""
    rng = np.random.default_rng(11)
    name_sets = [["p.sigma", "p.tau"], ["p.sigma", "q.tau"], ["p.sigma"], ["p.sigma", "p.tau", "p.x"],
                 ["p.sigm", "p.tau"], ["p.sigma", "p.ta", "u"], [], ["\u00e9.sigma", "p.tau"]]
    messages = []
    for names in name_sets:
        for frame in ("", "abcd"):
            for n in (1, 3):
                values = rng.standard_normal((n, max(len(names), 1)))
                messages.append(cdr.encode_trajectory(5 * 10**9 + 7, names, np.arange(n) * 10**6,
                                                      positions=values, frame_id=frame))
    base, three = messages[0], messages[1]                       # 1 and 3 points
    variants = messages + [base[:k] for k in range(len(base) + 1)] + [bytearray(base), memoryview(base)]
    for data in (base, three):
        for i in range(4, len(data)):                            # names, counts, lengths, values, ...
            broken = bytearray(data)
            broken[i] ^= 0x81
            variants.append(bytes(broken))
    for data in variants:
        expected = _decoded(data, cold=True)
        for other in (base, messages[5], messages[-1]):
            cdr.decode_trajectory(other)                  # the caches hold other blocks
            assert _decoded(data) == expected
        assert _decoded(data) == expected                 # and this one's, if it had one
    assert len(cdr._names_seen) <= cdr._NAMES_SEEN
    cdr.decode_trajectory(base)
    monkeypatch.setattr(cdr.CdrReader, "strings", None)         # a seen block needs no parse
    assert cdr.decode_trajectory(base).joint_names == ["p.sigma", "p.tau"]
