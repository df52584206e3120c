"""Robot descriptions for the simulator's verification tests (closed-form cases), and the
description checks of flexrobot_sim.robot (dotted-key overrides, bad input naming the key)."""

import math

import pytest
import yaml
from helpers import default_spec, single_link_spec, tube

from flexrobot_common.errors import UserError
from flexrobot_sim.robot import load_robot, parse_robot


# ----------------------------------------------------------------------------- robot.py checks
def test_default_robot_is_the_papers_3dof_arm():
    r = load_robot()
    assert r.joint_names == ["base", "shoulder", "elbow"]
    assert [lk.name for lk in r.links] == ["link1", "link2"]
    assert r.joints[0].axis.tolist() == [0.0, 0.0, 1.0]
    for lk in r.links:
        assert lk.section.profile == "hollow_square"
        assert lk.section.a_m == pytest.approx(0.035) and lk.section.t_m == pytest.approx(0.004)
    # moved mass = links + the housings they carry (the elbow unit), from the area and density
    A, _ = tube()
    expect = sum(A * lk.length_m * lk.material.density_kg_m3 for lk in r.links) + r.joints[2].housing.mass_kg
    assert r.mass_kg == pytest.approx(expect, rel=1e-12)


def test_overrides_are_one_based_and_change_the_mass():
    base = load_robot()
    thin = load_robot(overrides=["links.1.section.t=0.002"])
    assert thin.links[0].section.t_m == pytest.approx(0.002)
    assert thin.links[1].section.t_m == pytest.approx(0.004)
    A4, _ = tube(t=0.004)
    A2, _ = tube(t=0.002)
    dm = (A4 - A2) * base.links[0].length_m * base.links[0].material.density_kg_m3
    assert base.mass_kg - thin.mass_kg == pytest.approx(dm, rel=1e-12)
    d = load_robot(overrides={"links.2.section.t": 0.003, "joints.3.housing.mass": 1.5})
    assert d.links[1].section.t_m == pytest.approx(0.003) and d.joints[2].housing.mass_kg == 1.5
    # the effective description round-trips through to_yaml
    again = parse_robot(yaml.safe_load(d.to_yaml()))
    assert again.mass_kg == pytest.approx(d.mass_kg, rel=1e-15)


@pytest.mark.parametrize("override, names", [
    ("links.1.section.q=1", "links.1.section.q"),
    ("links.3.section.t=0.003", "links.3"),
    ("joints.2.gearbox.stifness=1e4", "joints.2.gearbox.stifness"),
    ("bogus=1", "robot.bogus"),
    ("links.1.section.t=0", "links.1.section.t"),
    ("links.2.section.t=0.0175", "links.2.section.t"),
    ("links.1.length=-0.5", "links.1.length"),
    ("links.1.material=Unobtainium", "links.1.material"),
    ("joints.1.gearbox.stiffness=0", "joints.1.gearbox.stiffness"),
    ("trajectory.waypoints=[[0, 0.3, -0.6], [0, 2.5, -0.6]]", "joints.2.limits"),
    ("joints.1.limits.v_max=0.1", "joints.1.limits.v_max"),
    ("trajectory.j_max=-1", "trajectory.j_max"),
    ("simulation.shape_functions.kind=splines", "simulation.shape_functions.kind"),
])
def test_bad_input_names_the_key(override, names):
    with pytest.raises(UserError) as err:
        load_robot(overrides=[override])
    assert names in str(err.value)


def test_bad_files(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("joints: [\n")
    with pytest.raises(UserError, match="not valid YAML"):
        load_robot(str(bad))
    with pytest.raises(UserError, match="not found"):
        load_robot(str(tmp_path / "missing.yaml"))
    spec = default_spec()
    del spec["links"][0]["material"]
    with pytest.raises(UserError, match="links.1.material is missing"):
        parse_robot(spec)


def test_single_link_spec_is_valid():
    r = parse_robot(single_link_spec())
    assert r.links[0].section.torsion == "bredt"
    assert math.isfinite(r.mass_kg)
