"""End-effector pose from the chain walk, and the ModelData glossary (issue 15)."""

import re
from pathlib import Path

import numpy as np
import pytest

from flexrobot_sim import example_robots
from flexrobot_sim.dynamics.end_effector import end_effector_pose_series
from flexrobot_sim.dynamics.kinematics import chain
from flexrobot_sim.dynamics.model import GLOSSARY, ModelData, build_model
from flexrobot_sim.dynamics.rigid_robot import rigid_end_effector_pose_series
from flexrobot_sim.dynamics.stress import root_loads_series

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.fixture(scope="module")
def one_link():
    return build_model(example_robots.elastic_chain(1))


@pytest.fixture(scope="module")
def three_links():
    return build_model(example_robots.elastic_chain(3, rigid_base=True))


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_rigid_one_link_pose_is_the_closed_form(one_link):
    """Joint about z at the origin, link clamped at x = 0.02 m, length 0.15 m, end effector 0.03 m
    beyond the tip: r = Rz(q) (0.2, 0, 0), R = Rz(q) when the link is undeformed."""
    D = one_link.data
    angles = np.array([0.0, 0.3, -1.2, 2.5])
    Q = np.zeros((angles.size, D.n))
    Q[:, 0] = angles
    Q[:, D.nj] = angles
    r, R = end_effector_pose_series(Q, D)
    assert r.shape == (4, 3) and R.shape == (4, 3, 3)
    for k, a in enumerate(angles):
        np.testing.assert_allclose(r[k], _rz(a) @ np.array([0.2, 0.0, 0.0]), rtol=0, atol=1e-15)
        np.testing.assert_allclose(R[k], _rz(a), rtol=0, atol=1e-15)


def test_small_tip_deflection_is_the_shape_function_value(one_link):
    """A bending coordinate q_v moves the tip by v(L) = G_t q (and the end effector with the tip
    rotation v'(L) by p_ee v'(L) more), to first order in q (foreshortening is second order)."""
    D = one_link.data
    q = np.zeros(D.n)
    q[2 * D.nj] = 1e-6                       # first v coordinate of the link
    r, R = end_effector_pose_series(q[None, :], D)
    v_tip = D.t_G[0, 0, 0] * 1e-6
    slope = D.t_Phi[0, 2, 0] * 1e-6          # v'(L): rotation about z
    np.testing.assert_allclose(r[0, 1], v_tip + 0.03 * slope, rtol=1e-9)
    np.testing.assert_allclose(R[0], _rz(slope), rtol=0, atol=1e-15)


def test_pose_agrees_with_the_full_chain_pass(three_links):
    D = three_links.data
    rng = np.random.default_rng(3)
    Q = np.zeros((5, D.n))
    Q[:, :2 * D.nj] = rng.uniform(-1.0, 1.0, (5, 2 * D.nj))
    Q[:, 2 * D.nj:] = rng.uniform(-2e-3, 2e-3, (5, D.n - 2 * D.nj))
    r, R = end_effector_pose_series(Q, D)
    for k in range(5):
        c = chain(Q[k], np.zeros(D.n), D)
        ee_r, ee_A = c.ee_r, c.ee_A
        np.testing.assert_allclose(r[k], ee_r, rtol=0, atol=1e-14)
        np.testing.assert_allclose(R[k], ee_A, rtol=0, atol=1e-14)
        np.testing.assert_allclose(R[k] @ R[k].T, np.eye(3), atol=1e-14)
    np.testing.assert_array_equal(r, three_links.end_effector_series(Q))


def test_rigid_walk_pose_is_the_closed_form(one_link):
    """The undeformed robot's walk: r = Rz(q) (0.2, 0, 0), R = Rz(q), as the elastic walk at q_e = 0."""
    angles = np.array([0.0, 0.3, -1.2, 2.5])
    r, R = rigid_end_effector_pose_series(angles[:, None], one_link.data)
    for k, a in enumerate(angles):
        np.testing.assert_allclose(r[k], _rz(a) @ np.array([0.2, 0.0, 0.0]), rtol=0, atol=1e-15)
        np.testing.assert_allclose(R[k], _rz(a), rtol=0, atol=1e-15)


def test_rigid_walk_is_the_chain_walk_at_zero_deflection(three_links):
    """Two models, one pose: at q_e = 0 the rigid walk (straight links) and the elastic chain walk
    put the end effector at the same point with the same frame."""
    D = three_links.data
    Qj = np.random.default_rng(5).uniform(-2.0, 2.0, (6, D.nj))
    Q = np.zeros((6, D.n))
    Q[:, :D.nj] = Q[:, D.nj:2 * D.nj] = Qj
    r_rigid, R_rigid = rigid_end_effector_pose_series(Qj, D)
    r, R = end_effector_pose_series(Q, D)
    np.testing.assert_allclose(r_rigid, r, rtol=0, atol=1e-15)
    np.testing.assert_allclose(R_rigid, R, rtol=0, atol=1e-15)
    Q[:, 2 * D.nj:] = 1e-3                      # a deflection moves the elastic pose, not the rigid one
    assert np.abs(end_effector_pose_series(Q, D)[0] - r_rigid).max() > 1e-4


def test_root_loads_walk_returns_the_end_effector_pose(three_links):
    """The simulation's actual path comes from the root loads' walk: the same pose as the chain walk
    at rest (positions do not depend on velocities and accelerations), bit for bit."""
    D = three_links.data
    rng = np.random.default_rng(7)
    Q = rng.uniform(-1.0, 1.0, (5, D.n))
    Q[:, 2 * D.nj:] *= 2e-3
    V, ACC = rng.normal(0.0, 1.0, (5, D.n)), rng.normal(0.0, 5.0, (5, D.n))
    loads, ee_r, ee_A = root_loads_series(Q, V, ACC, D)
    assert loads.shape == (5, 3, 6)
    r, R = end_effector_pose_series(Q, D)
    np.testing.assert_array_equal(ee_r, r)
    np.testing.assert_array_equal(ee_A, R)


def test_every_model_data_field_is_in_the_glossary():
    assert list(GLOSSARY) == list(ModelData._fields)
    for name, (symbol, meaning, unit, ref) in GLOSSARY.items():
        assert symbol and meaning and unit and ref, name


def test_readme_glossary_is_the_module_glossary():
    text = README.read_text()
    section = text.split("## Model data glossary", 1)[1].split("\n## ", 1)[0]
    rows = {m.group(1): m.group(2) for m in re.finditer(r"^\| `(\w+)` \| (.*) \|$", section, re.M)}
    assert list(rows) == list(GLOSSARY)
    for name, entry in GLOSSARY.items():
        assert rows[name] == " | ".join(entry), name
