"""URDF in and out (issue 16 part 3): the export parses with yourdfpy as a serial chain with our joint
axes, origins and forward kinematics; export -> import gives the same modes and moved mass (1e-9),
with the flexrobot extension and from a plain URDF plus options; a plain URDF whose link runs off
its frame's x axis imports as the equivalent robot file; bad input is one line and exit 2 with
nothing written; sim_node latches the URDF on /robot_description for late joiners."""

import copy
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from flexrobot_common import cdr, topics
from flexrobot_common.paths import config_file
from flexrobot_sim.cli import main
from flexrobot_sim.dynamics.model import build_model
from flexrobot_sim.robot import load_robot
from flexrobot_sim.urdf import EXTENSION_NS, export_urdf

REL = 1e-9
SHIPPED = yaml.safe_load(config_file("robot.yaml").read_text())
SECTIONS = ["--elastic", "link1=hollow_square:0.035:0.004", "--elastic", "link2=hollow_square:0.035:0.004"]


def twisted_spec() -> dict:
    """The shipped robot with everything the URDF mapping could get wrong: turned joint frames,
    offsets at the tips and beside the axes, a link clamped off the joint origin, rectangle and
    circle tubes of two materials, full inertia tensors, a massless housing, no velocity limit."""
    s = copy.deepcopy(SHIPPED)
    j1, j2, j3 = s["joints"]
    j1.update(offset=[0.01, -0.02, 0.0], rpy=[0.1, -0.05, 0.2])
    j2.update(offset=[0.02, 0.01, 0.45], rpy=[0.0, 0.0, 0.3])
    j2["housing"] = {"mass": 6.0, "cog": [0.01, 0.02, -0.03],
                     "inertia": [[0.03, 0.002, -0.001], [0.002, 0.025, 0.0005], [-0.001, 0.0005, 0.028]]}
    j3.update(offset=[0.03, 0.0, 0.015], rpy=[0.05, 0.1, -0.1], axis=[0.1, -1.0, 0.05])
    j3["housing"] = {"mass": 0.0}
    j3["limits"] = {"q_min": -2.6, "q_max": 2.6}
    s["links"][0].update(offset=[0.04, 0.0, 0.01], section={"profile": "hollow_rectangle", "b": 0.04, "h": 0.03,
                                                            "t": 0.003})
    s["links"][1].update(material="S355", section={"profile": "hollow_circle", "d": 0.03, "t": 0.002,
                                                  "torsion": "bredt"})
    s["payload"] = {"mass": 1.5, "cog": [0.05, 0.01, -0.02],
                    "inertia": [[0.002, 0.0001, 0.0], [0.0001, 0.003, -0.0002], [0.0, -0.0002, 0.0025]]}
    s["end_effector"] = {"offset": [0.08, 0.0, 0.01]}
    return s


def write_robot(path: Path, spec: dict) -> Path:
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def one_error_line(capsys, *fragments) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexrobot: error: "), err
    for f in fragments:
        assert f in lines[0], lines[0]
    return lines[0]


def modes_and_mass(capsys, robot_file):
    """`flexrobot modes --json` frequencies (Hz) and the moved mass m(p) of a robot file."""
    capsys.readouterr()
    assert main(["modes", "--robot", str(robot_file), "--json"]) == 0
    freqs = np.array([m["frequency_hz"] for m in json.loads(capsys.readouterr().out)["modes"]])
    return freqs, load_robot(str(robot_file)).mass_kg


def assert_same_robot(capsys, original, imported) -> None:
    f0, m0 = modes_and_mass(capsys, original)
    f1, m1 = modes_and_mass(capsys, imported)
    assert f1.shape == f0.shape
    np.testing.assert_allclose(f1, f0, rtol=REL, atol=0)
    assert m1 == pytest.approx(m0, rel=REL, abs=0)


@pytest.fixture(scope="module")
def twisted(tmp_path_factory):
    d = tmp_path_factory.mktemp("twisted")
    robot_file = write_robot(d / "twisted.yaml", twisted_spec())
    assert main(["urdf", "export", "--robot", str(robot_file), "-o", str(d / "twisted.urdf")]) == 0
    return robot_file, d / "twisted.urdf"


# ----------------------------------------------------------------------------- export
@pytest.mark.parametrize("which", ["shipped", "twisted"])
def test_export_reads_back_with_yourdfpy_as_our_serial_chain(which, twisted, tmp_path):
    import yourdfpy

    if which == "shipped":
        urdf_file = tmp_path / "robot.urdf"
        assert main(["urdf", "export", "-o", str(urdf_file)]) == 0
        robot = load_robot(None)
    else:
        robot, urdf_file = load_robot(str(twisted[0])), twisted[1]
    u = yourdfpy.URDF.load(str(urdf_file), build_scene_graph=True, load_meshes=False)
    assert u.base_link == "world"
    children = {}
    for j in u.robot.joints:
        children.setdefault(j.parent, []).append(j.name)
    assert all(len(c) == 1 for c in children.values()), children          # a serial chain
    assert u.actuated_joint_names == robot.joint_names
    for ours in robot.joints:
        j = u.joint_map[ours.name]
        assert j.type == "revolute"
        np.testing.assert_allclose(j.axis, ours.axis, rtol=0, atol=1e-15)
        np.testing.assert_allclose(j.origin[:3, 3], ours.offset_m, rtol=0, atol=1e-15)
        np.testing.assert_allclose(j.origin[:3, :3], ours.rotation, rtol=0, atol=1e-14)
        assert (j.limit.lower, j.limit.upper) == (ours.q_min_rad, ours.q_max_rad)
    # the rigid forward kinematics of both agree at a pose: yourdfpy's tool0 is our end-effector point
    model = build_model(robot)
    for q in ([0.3, 0.4, -0.7], [-1.0, 1.2, 2.0]):
        u.update_cfg(np.array(q))
        ee = model.end_effector_series(model.rigid_state(np.array(q))[None, :])[0]
        np.testing.assert_allclose(u.get_transform("tool0", "world")[:3, 3], ee, rtol=0, atol=1e-12)
    # the inertials: housings plus tubes, the payload; their sum is the robot's mass
    total = sum(link.inertial.mass for link in u.robot.links if link.inertial is not None)
    tubes = sum(lk.mass_kg for lk in robot.links)
    housings = sum(j.housing.mass_kg for j in robot.joints)
    assert total == pytest.approx(tubes + housings + robot.payload.mass_kg, rel=1e-12)


def test_export_without_extension_is_plain_urdf(tmp_path):
    urdf_file = tmp_path / "plain.urdf"
    assert main(["urdf", "export", "--no-extension", "-o", str(urdf_file)]) == 0
    text = urdf_file.read_text()
    assert EXTENSION_NS not in text and "flexrobot:extension" not in text


# ----------------------------------------------------------------------------- round trips
def test_round_trip_with_the_extension_gives_the_same_modes_and_mass(tmp_path, capsys):
    urdf_file, out = tmp_path / "robot.urdf", tmp_path / "robot.yaml"
    assert main(["urdf", "export", "-o", str(urdf_file)]) == 0
    assert main(["urdf", "import", str(urdf_file), *SECTIONS, "-o", str(out)]) == 0
    assert_same_robot(capsys, config_file("robot.yaml"), out)
    spec = yaml.safe_load(out.read_text())
    for ours, theirs in zip(SHIPPED["joints"], spec["joints"], strict=True):     # the values themselves
        for key in ("offset", "axis", "gearbox", "housing", "control", "limits"):
            assert theirs[key] == ours[key], key


def test_round_trip_of_the_twisted_robot(twisted, tmp_path, capsys):
    robot_file, urdf_file = twisted
    out = tmp_path / "twisted.yaml"
    assert main(["urdf", "import", str(urdf_file), "-o", str(out)]) == 0       # the extension has the sections
    assert_same_robot(capsys, robot_file, out)
    spec = yaml.safe_load(out.read_text())
    assert spec["joints"][2]["limits"]["v_max"] == math.inf
    assert spec["joints"][2]["housing"]["mass"] == 0.0
    assert spec["links"][0]["offset"] == [0.04, 0.0, 0.01]


def test_round_trip_of_a_plain_urdf_with_options(tmp_path, capsys):
    """What URDF cannot carry comes from the options: the gear stiffnesses (the modes hold the
    motors, so gear ratio, rotor inertia and PD gains do not enter) and the load case's pose."""
    urdf_file, out = tmp_path / "plain.urdf", tmp_path / "robot.yaml"
    assert main(["urdf", "export", "--no-extension", "-o", str(urdf_file)]) == 0
    traj = yaml.safe_dump(SHIPPED["trajectory"], default_flow_style=True).strip()
    assert main(["urdf", "import", str(urdf_file), *SECTIONS, "--gear-stiffness", "base=1.5e4",
                 "--gear-stiffness", "shoulder=1e4", "--gear-stiffness", "elbow=5e3", "--kp", "8000",
                 "--set", f"trajectory={traj}", "-o", str(out)]) == 0
    assert_same_robot(capsys, config_file("robot.yaml"), out)
    spec = yaml.safe_load(out.read_text())
    assert [j["gearbox"]["ratio"] for j in spec["joints"]] == [100.0] * 3          # the stated default
    assert [j["control"]["kp"] for j in spec["joints"]] == [8000.0] * 3
    assert [j["gearbox"]["torque_max"] for j in spec["joints"]] == [400.0, 400.0, 150.0]   # URDF effort


def _inertia_xml(m, cog, I) -> str:
    return (f'<inertial><origin xyz="{cog[0]!r} {cog[1]!r} {cog[2]!r}"/><mass value="{m!r}"/>'
            f'<inertia ixx="{I[0][0]!r}" ixy="{I[0][1]!r}" ixz="{I[0][2]!r}" iyy="{I[1][1]!r}" iyz="{I[1][2]!r}" '
            f'izz="{I[2][2]!r}"/></inertial>')


def test_plain_urdf_link_along_z_imports_as_the_turned_robot(tmp_path, capsys):
    """A hand-written two-joint URDF whose arm runs along its frame's z axis (next joint at z = L):
    the import turns the joint frame so the tube runs along x and takes the closed-form tube
    (rho A L, I = rho L I_sec + m L^2/12) out of the link's inertial; the result equals the robot
    file written by hand in the turned frame (Ry(-90 deg): x -> z)."""
    a, t, L, rho = 0.03, 0.003, 0.6, 2700.0
    A = a * a - (a - 2 * t) ** 2
    I_sec = (a**4 - (a - 2 * t) ** 4) / 12.0
    m_t = rho * A * L
    bend = rho * I_sec * L + m_t * L * L / 12.0
    # housing in the URDF link frame: 3 kg at 2 cm along z; the tube runs along z there
    m_h, c_h = 3.0, np.array([0.0, 0.0, 0.02])
    I_h = np.diag([0.01, 0.012, 0.008])
    c_t = np.array([0.0, 0.0, L / 2])
    I_t = np.diag([bend, bend, 2 * rho * I_sec * L])
    m = m_h + m_t
    c = (m_h * c_h + m_t * c_t) / m
    steiner = lambda mm, d: mm * (d @ d * np.eye(3) - np.outer(d, d))      # noqa: E731
    I = I_h + steiner(m_h, c_h - c) + I_t + steiner(m_t, c_t - c)
    urdf = f"""<?xml version="1.0"?>
<robot name="vertical">
  <link name="base"/>
  <joint name="turn" type="revolute"><parent link="base"/><child link="arm"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.5" upper="1.5" effort="200" velocity="2"/></joint>
  <link name="arm">{_inertia_xml(m, c, I.tolist())}</link>
  <joint name="tip" type="fixed"><parent link="arm"/><child link="flange"/><origin xyz="0 0 {L!r}"/></joint>
  <link name="flange">{_inertia_xml(1.0, [0.0, 0.0, 0.05], np.diag([0.001, 0.001, 0.001]).tolist())}</link>
  <joint name="tcp" type="fixed"><parent link="flange"/><child link="tool"/><origin xyz="0 0 0.1"/></joint>
  <link name="tool"/>
</robot>
"""
    urdf_file, out = tmp_path / "vertical.urdf", tmp_path / "vertical.yaml"
    urdf_file.write_text(urdf)
    assert main(["urdf", "import", str(urdf_file), "--elastic", f"arm=hollow_square:{a}:{t}", "--gear-stiffness",
                 "2e4", "--set", "trajectory.waypoints=[[0.3], [0.6]]", "-o", str(out)]) == 0
    # the same robot by hand, in the turned frame (x' = z, y' = y, z' = -x): tube along x'
    turn = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])     # Ry(-90 deg), columns x', y', z'
    spec = yaml.safe_load(out.read_text())
    by_hand = copy.deepcopy(spec)
    joint = by_hand["joints"][0]
    joint.update(offset=[0.0, 0.0, 0.3], rpy=[0.0, -math.pi / 2, 0.0], axis=(turn.T @ [1.0, 0.0, 0.0]).tolist())
    joint["housing"] = {"mass": m_h, "cog": (turn.T @ c_h).tolist(), "inertia": (turn.T @ I_h @ turn).tolist()}
    by_hand["links"] = [{"joint": "turn", "length": L, "offset": [0.0, 0.0, 0.0], "material": "EN AW-6082 T6",
                         "section": {"profile": "hollow_square", "a": a, "t": t}}]
    by_hand["payload"] = {"mass": 1.0, "cog": (turn.T @ [0.0, 0.0, 0.05]).tolist(), "inertia": [0.001] * 3}
    by_hand["end_effector"] = {"offset": (turn.T @ [0.0, 0.0, 0.1]).tolist()}
    hand_file = write_robot(tmp_path / "by_hand.yaml", by_hand)
    assert_same_robot(capsys, hand_file, out)
    assert spec["links"][0]["length"] == L
    assert spec["joints"][0]["housing"]["mass"] == pytest.approx(m_h, rel=1e-12)


# ----------------------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def plain_urdf(tmp_path_factory):
    path = tmp_path_factory.mktemp("plain") / "plain.urdf"
    assert main(["urdf", "export", "--no-extension", "-o", str(path)]) == 0
    return path.read_text()


def _branched(text):
    extra = ('<link name="camera"><inertial><mass value="0.2"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" '
             'iyz="0" izz="1e-4"/></inertial></link><joint name="camera_fixed" type="fixed"><parent link="link1"/>'
             '<child link="camera"/><origin xyz="0.3 0 0.03"/></joint></robot>')
    return text.replace("</robot>", extra)


def _no_inertial(text):
    return re.sub(r'(<link name="base_link">)\s*<inertial>.*?</inertial>', r"\1", text, flags=re.S)


def _prismatic(text):
    return text.replace('<joint name="elbow" type="revolute">', '<joint name="elbow" type="prismatic">')


def _light_link(text):
    return re.sub(r'(<link name="link1">\s*<inertial>\s*<origin[^>]*>\s*)<mass value="[^"]*"', r'\1<mass value="0.5"',
                  text)


def _no_ixz(text):
    return re.sub(r'(<link name="link2">.*?) ixz="[^"]*"', r"\1", text, count=1, flags=re.S)


BAD_URDFS = {
    "branched": (_branched, SECTIONS, ["not a serial chain", "link1", "camera_fixed"]),
    "missing inertial": (_no_inertial, SECTIONS, ["base_link", "no <inertial>"]),
    "unknown elastic link": (lambda s: s, ["--elastic", "forearm=hollow_square:0.035:0.004"],
                             ["--elastic forearm", "no link 'forearm'"]),
    "does not parse": (lambda s: s.replace("</robot>", ""), SECTIONS, ["does not parse as XML"]),
    "not a URDF": (lambda s: "<launch/>", SECTIONS, ["<launch>", "not <robot>"]),
    "prismatic": (_prismatic, SECTIONS, ["'elbow'", "prismatic"]),
    "no elastic link": (lambda s: s, [], ["links is empty"]),
    "tube heavier than its link": (_light_link, SECTIONS, ["link1", "below", "must include the tube"]),
    "inertia entry missing": (_no_ixz, SECTIONS, ["link 'link2'", "'ixz'"]),
    "last link elastic": (lambda s: s, ["--elastic", "tool0=hollow_square:0.035:0.004"], ["tool0", "fixed joint"]),
}


@pytest.mark.parametrize("case", list(BAD_URDFS))
def test_bad_urdf_is_one_line_and_nothing_written(case, plain_urdf, tmp_path, capsys):
    edit, options, fragments = BAD_URDFS[case]
    urdf_file, out = tmp_path / "bad.urdf", tmp_path / "robot.yaml"
    urdf_file.write_text(edit(plain_urdf))
    capsys.readouterr()
    assert main(["urdf", "import", str(urdf_file), *options, "-o", str(out)]) == 2
    one_error_line(capsys, *fragments)
    assert list(tmp_path.iterdir()) == [urdf_file]           # no output, no temporary


@pytest.mark.parametrize("spec, fragments", [
    ("link1", ["must be LINK=profile:sizes"]),
    ("link1=hollow_square:0.035", ["needs 2 sizes (a:t)"]),
    ("link1=hollow_triangle:0.03:0.003", ["profile 'hollow_triangle'", "hollow_square"]),
    ("link1=hollow_square:abc:0.004", ["a = 'abc' is not a number"]),
    ("link1=hollow_square:0.035:0.02", ["--elastic link1.t", "below half the edge"]),
    ("link1=hollow_square:0.035:0.004:Unobtainium", ["--elastic link1", "unknown material 'Unobtainium'"]),
])
def test_malformed_elastic_spec_is_one_line(spec, fragments, plain_urdf, tmp_path, capsys):
    urdf_file, out = tmp_path / "plain.urdf", tmp_path / "robot.yaml"
    urdf_file.write_text(plain_urdf)
    capsys.readouterr()
    assert main(["urdf", "import", str(urdf_file), "--elastic", spec, "-o", str(out)]) == 2
    one_error_line(capsys, *fragments)
    assert not out.exists()


def test_joint_option_errors_and_outputs_that_are_inputs(plain_urdf, tmp_path, capsys):
    urdf_file = tmp_path / "plain.urdf"
    urdf_file.write_text(plain_urdf)
    out = str(tmp_path / "r.yaml")
    for argv, fragments in (
            ([*SECTIONS, "--gear-stiffness", "wrist=1e4", "-o", out], ["no revolute joint 'wrist'"]),
            ([*SECTIONS, "--kp", "base=fast", "-o", out], ["--kp 'base=fast'", "not a number"]),
            ([*SECTIONS, "-o", str(tmp_path / "r.txt")], ["must end in .yaml"]),
            ([*SECTIONS, "-o", str(urdf_file.with_suffix(".yaml")), "--materials", str(urdf_file.with_suffix(".yaml"))],
             ["is an input"])):
        capsys.readouterr()
        assert main(["urdf", "import", str(urdf_file), *argv]) == 2
        one_error_line(capsys, *fragments)
    capsys.readouterr()
    assert main(["urdf", "export", "-o", str(config_file("robot.yaml"))]) == 2
    one_error_line(capsys, "must end in .urdf")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain.urdf"]


@pytest.mark.parametrize("edit, fragments", [
    (lambda s: s.replace("length: 0.9", "length: long"), ["extension> links.link1", "length"]),
    (lambda s: s.replace("format: 1\n", "format: 7\n"), ["not a format 1", "--no-extension"]),
    (lambda s: s.replace('<origin xyz="0.9 0.0 0.0"', '<origin xyz="0.8 0.0 0.0"'), ["link1", "was edited"]),
    (lambda s: s.replace('joint name="elbow"', 'joint name="wrist"'), ["the joint 'elbow'", "was edited"]),
])
def test_a_broken_extension_is_one_line(edit, fragments, tmp_path, capsys):
    urdf_file, out = tmp_path / "robot.urdf", tmp_path / "robot.yaml"
    assert main(["urdf", "export", "-o", str(urdf_file)]) == 0
    urdf_file.write_text(edit(urdf_file.read_text()))
    capsys.readouterr()
    assert main(["urdf", "import", str(urdf_file), "-o", str(out)]) == 2
    one_error_line(capsys, *fragments)
    assert not out.exists()


def test_export_text_is_deterministic_and_names_the_extension_namespace():
    robot = load_robot(None)
    text = export_urdf(robot)
    assert text == export_urdf(load_robot(None))
    assert f'xmlns:flexrobot="{EXTENSION_NS}"' in text


# ----------------------------------------------------------------------------- /robot_description
def test_sim_node_latches_the_urdf_for_a_late_subscriber(ros_env, tmp_path):
    import yourdfpy
    from ros_helpers import NodeProcess, nodes_stopped, ros_node, spin_until
    from std_msgs.msg import String

    from flexrobot_common.ros_node import run_info_reader_qos

    sim = NodeProcess("sim_node", {"real_time_factor": 1.0, "cycles": 0}, ros_env, tmp_path)
    with nodes_stopped(sim):
        sim.wait_for_log("simulating", timeout=120)      # published before: the probe below joins late
        got: list = []
        with ros_node(ros_env) as (node, ex):
            node.create_subscription(String, topics.ROBOT_DESCRIPTION, got.append, run_info_reader_qos(), raw=True)
            spin_until(ex, lambda: got, 60, "/robot_description")
        assert sim.stop() == 0, sim.log
    text = cdr.decode_string(got[0])
    assert text == export_urdf(load_robot(None))
    path = tmp_path / "received.urdf"
    path.write_text(text)
    u = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False)
    assert u.actuated_joint_names == load_robot(None).joint_names
