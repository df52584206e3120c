"""End-effector pose from the chain walk, and the ModelData glossary (issue 15)."""

import re
from pathlib import Path

import numpy as np
import pytest

from flexrobot_sim import example_robots
from flexrobot_sim.dynamics.end_effector import end_effector_pose_series
from flexrobot_sim.dynamics.kinematics import chain
from flexrobot_sim.dynamics.model import GLOSSARY, ModelData, build_model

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
