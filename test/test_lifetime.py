"""Algorithm 2 on constant-amplitude histories against hand-computed damage, and on random
histories against an independent path (numpy eq. 7 + the `rainflow` package + Miner)."""

import math

import numpy as np
import pytest
import rainflow

from flexrobot_common.errors import UserError
from flexrobot_fatigue.accumulator import analyse_point
from flexrobot_fatigue.cutting_plane import shear_on_planes
from flexrobot_fatigue.material import get_material
from flexrobot_fatigue.miner import miner_damage

S355 = get_material("S355")
SW, M, K, ND = S355.sigma_W_pa, S355.M_sigma, S355.k, S355.N_D
PER_PERIOD = 40          # samples per load cycle; cos(k 2 pi / 40) hits -1 and +1 exactly


def _cosine_history(mean, amp, cycles, dt=1e-3):
    """mean - amp cos(2 pi t / T), valley to valley over whole cycles."""
    k = np.arange(cycles * PER_PERIOD + 1)
    return k * dt, mean - amp * np.cos(2 * np.pi * k / PER_PERIOD)


def _fkm(sigma_m):
    """FKM Haigh diagram written out from the guideline's four regions (test-side closed form)."""
    if sigma_m <= -SW / (1 - M):
        return SW / (1 - M)
    if sigma_m <= SW / (1 + M):
        return SW - M * sigma_m
    if sigma_m < SW * (3 + M) / (1 + M) ** 2:
        return SW * (1 + M / 3) / (1 + M) - M / 3 * sigma_m
    return SW * (3 + M) / (3 * (1 + M) ** 2)


def _damage(n, sigma_a, sigma_m):
    sd = _fkm(sigma_m)
    return n * (sigma_a / sd) ** K / ND if sigma_a > sd else 0.0


def test_axial_constant_amplitude():
    # tau_phi = -sigma sin(2 phi)/2: amplitude sigma_a/2 at 45 and 135 deg, so Tresca gives sigma_a
    t, sigma = _cosine_history(0.0, 300e6, 20)
    r = analyse_point(t, sigma, np.zeros_like(sigma), S355)
    assert r.damage == pytest.approx(_damage(20, 300e6, 0.0), rel=1e-9)
    assert r.critical_angle_deg in (45.0, 135.0)
    assert r.cycles == pytest.approx(20.0)
    assert r.t_task_s == pytest.approx(20 * PER_PERIOD * 1e-3)
    assert r.lifetime_s == pytest.approx(r.t_task_s / r.damage)


def test_torsion_constant_amplitude():
    # tau_phi = tau cos(2 phi): amplitude tau_a at 0 deg, Tresca sigma_a = 2 tau_a
    t, tau = _cosine_history(0.0, 140e6, 12)
    r = analyse_point(t, np.zeros_like(tau), tau, S355)
    assert r.damage == pytest.approx(_damage(12, 2 * 140e6, 0.0), rel=1e-9)
    assert r.critical_angle_deg in (0.0, 90.0)


@pytest.mark.parametrize("mean", [60e6, 180e6, 400e6, -260e6])   # FKM regions II, III, IV, I
def test_axial_with_mean_stress(mean):
    # at 135 deg tau_phi = +sigma/2 (Tresca sigma_m = +mean); at 45 deg the mean is -mean
    t, sigma = _cosine_history(mean, 260e6, 10)
    r = analyse_point(t, sigma, np.zeros_like(sigma), S355)
    expected = max(_damage(10, 260e6, mean), _damage(10, 260e6, -mean))
    assert expected > 0
    assert r.damage == pytest.approx(expected, rel=1e-9)
    assert r.critical_angle_deg == (135.0 if mean > 0 else 45.0)


def test_torsion_with_mean_stress():
    t, tau = _cosine_history(50e6, 130e6, 8)
    r = analyse_point(t, np.zeros_like(tau), tau, S355)
    assert r.damage == pytest.approx(_damage(8, 260e6, 100e6), rel=1e-9)
    assert r.critical_angle_deg == 0.0


def test_combined_in_phase_loading_critical_plane():
    # sigma_a / 2 = tau_a: tau_phi amplitude R sqrt(2) at 2 phi = 135 deg (phi = 67.5), R = tau_a
    t, sigma = _cosine_history(0.0, 200e6, 6)
    tau = sigma / 2
    r = analyse_point(t, sigma, tau, S355, angles_deg=np.arange(0.0, 180.0, 0.5))
    radius = np.hypot(200e6 / 2, 100e6)
    assert r.damage == pytest.approx(_damage(6, 2 * radius, 0.0), rel=1e-9)
    assert r.critical_angle_deg in (67.5, 157.5)


def test_below_endurance_limit_is_infinite_life():
    t, sigma = _cosine_history(0.0, 0.95 * SW, 30)
    r = analyse_point(t, sigma, np.zeros_like(sigma), S355)
    assert r.damage == 0.0 and math.isinf(r.lifetime_s)
    assert r.cycles == pytest.approx(30.0)
    assert r.utilisation == pytest.approx(0.95, rel=1e-9)   # closest plane: sigma_a / sigma_D,a*
    assert r.critical_angle_deg in (45.0, 135.0)


def test_miner_elementary_and_haibach_below_the_limit():
    t, sigma = _cosine_history(0.0, 0.5 * SW, 10)
    zero = np.zeros_like(sigma)
    el = analyse_point(t, sigma, zero, S355, miner="elementary")
    hb = analyse_point(t, sigma, zero, S355, miner="haibach")
    assert el.damage == pytest.approx(10 * 0.5 ** K / ND, rel=1e-9)
    assert hb.damage == pytest.approx(10 * 0.5 ** (2 * K - 1) / ND, rel=1e-9)


def test_goodman_option():
    t, sigma = _cosine_history(100e6, 250e6, 5)
    r = analyse_point(t, sigma, np.zeros_like(sigma), S355, haigh="goodman")
    sd = SW * (1 - 100e6 / S355.R_m_pa)
    assert r.damage == pytest.approx(5 * (250e6 / sd) ** K / ND, rel=1e-9)


@pytest.mark.parametrize("haigh, miner", [("fkm", "original"), ("fkm", "haibach"), ("goodman", "elementary")])
def test_random_history_matches_independent_path(haigh, miner):
    rng = np.random.default_rng(7)
    n = 4000
    t = np.arange(n) * 1e-3
    sigma = 250e6 * np.sin(np.cumsum(rng.normal(0, 0.2, n))) + 20e6 * rng.standard_normal(n)
    tau = 120e6 * np.sin(np.cumsum(rng.normal(0, 0.3, n)))
    angles = np.arange(0.0, 180.0, 7.5)
    r = analyse_point(t, sigma, tau, S355, angles_deg=angles, haigh=haigh, miner=miner)
    ref = []
    for row in shear_on_planes(sigma, tau, angles):
        c = np.array([(rg, mean, cnt) for rg, mean, cnt, _, _ in rainflow.extract_cycles(row)])
        ref.append(miner_damage(2 * c[:, 1], c[:, 0], c[:, 2], S355, haigh=haigh, miner=miner))
    np.testing.assert_allclose(r.damage_per_plane, ref, rtol=1e-9)
    assert r.damage == max(r.damage_per_plane) > 0
    assert r.critical_angle_deg == angles[int(np.argmax(ref))]


def test_edge_series_and_input_errors():
    one = analyse_point([0.0], [1e8], [0.0], S355)
    assert one.damage == 0.0 and one.cycles == 0.0 and one.t_task_s == 0.0 and math.isinf(one.lifetime_s)
    const = analyse_point([0.0, 1.0, 2.0], [5e8] * 3, [1e8] * 3, S355)
    assert const.damage == 0.0 and const.cycles == 0.0
    with pytest.raises(UserError, match="not increasing at sample 2"):
        analyse_point([0.0, 1.0, 1.0], [0.0] * 3, [0.0] * 3, S355)
    with pytest.raises(UserError, match="non-finite"):
        analyse_point([0.0, 1.0], [0.0, np.inf], [0.0, 0.0], S355)
    with pytest.raises(UserError, match="differ in length"):
        analyse_point([0.0, 1.0], [0.0], [0.0, 0.0], S355)
