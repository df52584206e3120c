"""The deformed arm as visualization_msgs/MarkerArray (flexrobot_sim.markers): the geometry is the
simulator's centre line, a static cantilever puts the tip marker at the closed-form deflection times
the exaggeration, and a recording with markers decodes with mcap-ros2-support and rosbags."""

import subprocess
import sys

import numpy as np
import pytest
from helpers import default_spec
from rclpy.serialization import deserialize_message
from ros_helpers import decode_everything, mcap_messages
from visualization_msgs.msg import MarkerArray

from flexrobot_common import cdr, topics
from flexrobot_common.errors import UserError
from flexrobot_sim import markers as mk
from flexrobot_sim import streams
from flexrobot_sim.bag import write_run_mcap
from flexrobot_sim.dynamics.kinematics import centre_line
from flexrobot_sim.dynamics.model import build_model
from flexrobot_sim.robot import load_robot, parse_robot
from flexrobot_sim.simulate import Simulator, simulate


@pytest.fixture(scope="module")
def robot_model():
    robot = load_robot()
    return robot, build_model(robot)


@pytest.fixture(scope="module")
def short_run():
    """A 1 s load case of the default robot at 500 Hz (small, fast)."""
    spec = default_spec()
    spec["trajectory"]["waypoints"] = [[0.0, 0.0, 0.0], [0.2, 0.1, 0.1]]
    spec["trajectory"]["dwell"] = 0.1
    robot = parse_robot(spec)
    return robot, simulate(robot, rate_hz=500.0)


def points(marker):
    return np.array([[p.x, p.y, p.z] for p in marker.points])


def by_ns(msg):
    return {(m.ns, m.id): m for m in msg.markers}


def test_vectorised_geometry_is_the_simulators_centre_line(robot_model):
    robot, model = robot_model
    geom = mk.ArmGeometry.of(robot, model)
    rng = np.random.default_rng(7)
    qa = rng.uniform(-1.5, 1.5, (12, model.data.nj))
    qe = rng.normal(0.0, 0.02, (12, model.ne))
    fr = geom.frames(qa, qe)
    for i in range(12):
        cl = centre_line(np.concatenate([qa[i], qa[i], qe[i]]), model.data)
        for k, pts in enumerate(cl.links):
            np.testing.assert_allclose(fr.links[k][i], pts, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fr.housings[i], cl.housings, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fr.ee[i], cl.ee_m, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fr.segments[i], cl.segments, rtol=0, atol=1e-12)
    # the stress points lie on the root section: at the section offset from the root, across the link
    p0 = fr.points[:, 0]
    root, axis = fr.links[0][:, 0], fr.links[0][:, 1] - fr.links[0][:, 0]
    yz = geom.point_yz[0]
    np.testing.assert_allclose(np.linalg.norm(p0 - root, axis=1), np.hypot(*yz), rtol=1e-12)
    qe0 = np.zeros_like(qe)                                  # undeformed: the first slice is on the axis
    fr0 = geom.frames(qa, qe0)
    axis0 = fr0.links[0][:, 1] - fr0.links[0][:, 0]
    assert np.abs(np.einsum("fa,fa->f", fr0.points[:, 0] - fr0.links[0][:, 0], axis0)).max() < 1e-12
    assert axis.shape == axis0.shape


def link1_tip_deflection(robot) -> float:
    """Closed-form tip deflection of link 1 of the horizontal arm (test_sim_static's cantilever):
    tip force and moment of what it carries plus its own weight, w = PL^3/3EI + ML^2/2EI + qL^4/8EI."""
    g = -robot.gravity_m_s2[2]
    j3, (l1, l2), pl = robot.joints[2], robot.links, robot.payload
    L1, L2 = l1.length_m, l2.length_m
    EI1 = l1.material.E_pa * l1.section.I_y_m4
    q1 = l1.mass_kg / L1 * g
    m3, mp, mL2 = j3.housing.mass_kg, pl.mass_kg, l2.mass_kg
    M = g * (m3 * j3.housing.cog_m[0] + mL2 * L2 / 2 + mp * (L2 + pl.cog_m[0]))
    P = g * (m3 + mL2 + mp)
    return -(P * L1**3 / (3 * EI1) + M * L1**2 / (2 * EI1) + q1 * L1**4 / (8 * EI1))


def test_static_cantilever_tip_marker_is_the_closed_form_deflection_times_the_exaggeration():
    spec = default_spec()
    spec["trajectory"]["waypoints"] = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]     # horizontal, stretched out
    robot = parse_robot(spec)
    sim = Simulator(robot)
    q = sim.static_equilibrium(np.zeros(3))
    nj = sim.model.data.nj
    geom = mk.ArmGeometry.of(robot, sim.model)
    w = link1_tip_deflection(robot)
    assert w < -1e-3                                           # a visible sag
    rigid = mk.MarkerSettings(exaggeration=1.0)
    for k in (1.0, 50.0):
        s = mk.MarkerSettings(exaggeration=k)
        data = mk.encode_marker_array(mk.arm_markers(geom, s, q[nj:2 * nj], q[2 * nj:]), 0, "world")
        msg = by_ns(deserialize_message(data, MarkerArray))
        zero = by_ns(deserialize_message(mk.encode_marker_array(
            mk.arm_markers(geom, rigid, q[nj:2 * nj], 0 * q[2 * nj:]), 0, "world"), MarkerArray))
        tip = points(msg[(f"links_x{k:g}", 0)])[-1]
        line = points(zero[("links_x1", 0)])
        axis = (line[-1] - line[0]) / np.linalg.norm(line[-1] - line[0])
        d = tip - line[-1]
        lateral = d - (d @ axis) * axis                     # across the (gear-turned) link axis
        assert lateral[2] < 0                               # downwards
        assert np.linalg.norm(lateral) == pytest.approx(k * abs(w), rel=1e-2)


def test_recording_with_markers_decodes_with_both_readers(short_run, tmp_path):
    robot, res = short_run
    out = tmp_path / "run.mcap"
    write_run_mcap(out, res)
    n = decode_everything(out)                              # every message, both readers (asserts equal counts)
    _, summary, msgs, _ = mcap_messages(out)
    frames = msgs[topics.ARM_MARKERS]
    assert n == sum(map(len, msgs.values()))
    assert len(frames) == round(res.t_task_s * 30) + 1      # 30 Hz of sim time, both ends
    schema = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert schema[topics.ARM_MARKERS] == "visualization_msgs/msg/MarkerArray"
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    geom = mk.ArmGeometry.of(robot, build_model(robot))
    s = mk.MarkerSettings()
    t_ns = streams.to_ns(res.t_s)
    seen = 0
    with open(out, "rb") as f:
        for _s, _ch, m, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=[topics.ARM_MARKERS]):
            i = int(np.searchsorted(t_ns, m.log_time))
            assert t_ns[i] == m.log_time == cdr.marker_array_stamp_ns(m.data)
            ns = {(x.ns, x.id) for x in msg.markers}
            assert ("links_x20", 0) in ns and ("links_x20", 1) in ns and ("critical_points", 0) in ns
            assert {x.header.frame_id for x in msg.markers} == {"world"}
            want = mk.arm_markers(geom, s, res.q_A_rad[i], res.q_e[i])
            got = {(x.ns, x.id): x for x in msg.markers}
            for k in (0, 1):
                np.testing.assert_allclose(points(got[("links_x20", k)]), want[k].points, rtol=0, atol=1e-12)
            actual = points(got[("ee_actual_path", 0)])
            np.testing.assert_allclose(actual[-1], res.ee_actual_m[i], rtol=0, atol=1e-12)   # the path ends here
            seen += 1
    assert seen == len(frames)
    # rate 0: no markers in the file
    quiet = tmp_path / "quiet.mcap"
    write_run_mcap(quiet, res, markers=mk.MarkerSettings(rate_hz=0.0))
    assert topics.ARM_MARKERS not in mcap_messages(quiet)[2]


def test_frames_do_not_depend_on_how_the_run_is_chunked(short_run):
    robot, res = short_run

    def marker_bytes(splits):
        enc = streams.SimStreamEncoder.from_result(res, markers=mk.MarkerStream.for_run(res.robot_yaml,
                                                                                       mk.MarkerSettings()))
        out = []
        edges = [0, *splits, res.t_s.size]
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            out += enc.encode(_rows(res, a, b), final=b == res.t_s.size)
        return [(m.log_time_ns, m.data) for m in out if m.topic == topics.ARM_MARKERS]

    whole = marker_bytes([])
    assert len(whole) == round(res.t_task_s * 30) + 1
    assert marker_bytes([17, 250, 251, 400]) == whole


def _rows(res, a, b):
    """Rows a..b of a SimResult, as a stream() chunk carries them."""
    import dataclasses

    fields = {}
    for f in dataclasses.fields(res):
        v = getattr(res, f.name)
        fields[f.name] = v[a:b] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == res.t_s.size else v
    return dataclasses.replace(res, **fields)


def test_critical_points_are_coloured_by_utilisation(robot_model):
    robot, model = robot_model
    st = mk.MarkerStream.for_robot(robot, mk.MarkerSettings(), model=model)
    names = st.geom.point_names
    st.set_utilisation({names[0]: 0.0, names[1]: 0.5, names[2]: 3.0, names[3]: float("nan")})
    t = np.arange(3) * 10_000_000
    qa, qe = np.zeros((3, model.data.nj)), np.zeros((3, model.ne))
    ee = np.zeros((3, 3))
    (_, data), = st.frames(t, qa, qe, ee, ee)
    crit = by_ns(deserialize_message(data, MarkerArray))[("critical_points", 0)]
    rgba = [(c.r, c.g, c.b) for c in crit.colors]
    assert len(rgba) == len(names)
    assert rgba[0] == (0.0, 1.0, 0.0) and rgba[1] == (1.0, 1.0, 0.0) and rgba[2] == (1.0, 0.0, 0.0)
    assert rgba[3] == pytest.approx(mk.UNKNOWN_RGBA[:3]) and rgba[4] == pytest.approx(mk.UNKNOWN_RGBA[:3])


def test_utilisation_is_read_from_the_fatigue_channels():
    names = ["a.damage", "a.utilisation", "b.lifetime_s", "b.utilisation"]
    data = cdr.encode_trajectory(0, names, [0], positions=np.array([[1e-3, 0.25, 5.0, 1.5]]))
    msg = cdr.decode_trajectory(data)
    assert mk.fatigue_utilisation(msg.joint_names, msg.positions[-1]) == {"a": 0.25, "b": 1.5}
    assert mk.fatigue_utilisation(["a.damage"], [0.1]) == {}


@pytest.mark.parametrize("kwargs, word", [({"rate_hz": -1.0}, "marker_rate_hz"),
                                          ({"exaggeration": 0.0}, "marker_exaggeration"),
                                          ({"frame_id": " "}, "frame_id")])
def test_bad_marker_settings_are_user_errors(kwargs, word):
    with pytest.raises(UserError, match=word):
        mk.MarkerSettings(**kwargs)


def test_sim_node_refuses_a_bad_marker_parameter_in_one_line(ros_env):
    done = subprocess.run([sys.executable, "-m", "flexrobot_sim.nodes.sim_node", "--ros-args",
                           "-p", "marker_exaggeration:=-5.0"], env=ros_env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2
    lines = [ln for ln in (done.stdout + done.stderr).splitlines() if ln.strip()]
    assert len(lines) == 1 and "marker_exaggeration" in lines[0] and "Traceback" not in lines[0]


def test_player_node_republishes_the_recorded_markers(short_run, ros_env, tmp_path):
    from ros_helpers import NodeProcess, collect, nodes_stopped, ros_node, spin_until

    _, res = short_run
    path = tmp_path / "run.mcap"
    write_run_mcap(path, res)
    recorded = [d for _, d in mcap_messages(path)[2][topics.ARM_MARKERS]]
    got: list = []
    with ros_node(ros_env) as (node, ex):
        collect(node, topics.ARM_MARKERS, MarkerArray, got)
        player = NodeProcess("player_node", {"bag": str(path), "rate": 0.0, "wait_timeout_s": 60.0,
                                             "wait_for_subscribers": [f"{topics.ARM_MARKERS}=1"]}, ros_env, tmp_path)
        with nodes_stopped(player):
            spin_until(ex, lambda: len(got) >= len(recorded) or player.proc.poll() is not None, 120, "the markers")
            spin_until(ex, lambda: player.proc.poll() is not None, 60, "the player to finish")
            assert player.wait() == 0, player.log
    assert [bytes(d) for d in got] == recorded


def test_marker_bytes_are_canonical_cdr(robot_model):
    """rosbags (strict: zeroed padding, exact lengths) re-serialises our MarkerArray to the same
    bytes, and rclpy's typed message of the decoded array serialises to the same length."""
    from rclpy.serialization import serialize_message
    from rosbags.typesys import Stores, get_typestore

    robot, model = robot_model
    geom = mk.ArmGeometry.of(robot, model)
    rng = np.random.default_rng(3)
    data = mk.encode_marker_array(mk.arm_markers(geom, mk.MarkerSettings(exaggeration=2.5), rng.normal(size=3),
                                                 rng.normal(0, 0.01, model.ne), utilisation={"link1.root.c1": 0.3}),
                                  1_234_567_891, "base_link")
    store = get_typestore(Stores.ROS2_JAZZY)
    msg = store.deserialize_cdr(data, mk.MARKER_TYPE)
    assert bytes(store.serialize_cdr(msg, mk.MARKER_TYPE)).ljust(len(data), b"\0") == data
    assert len(data) % 4 == 0 and {m.ns for m in msg.markers} >= {"links_x2.5", "critical_points"}
    assert msg.markers[0].header.stamp.sec == 1 and msg.markers[0].header.stamp.nanosec == 234_567_891
    typed = deserialize_message(data, MarkerArray)
    assert len(serialize_message(typed)) >= len(data) - 4 and typed.markers[0].header.frame_id == "base_link"
