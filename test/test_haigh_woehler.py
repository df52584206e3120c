"""Haigh diagram (FKM four regions, Goodman), synthetic Woehler line, Miner variants, materials."""

import numpy as np
import pytest
import yaml

from flexrobot_common.errors import UserError
from flexrobot_fatigue.haigh import endurance_amplitude, fkm_region_boundaries
from flexrobot_fatigue.material import fkm_mean_stress_sensitivity, get_material, load_materials
from flexrobot_fatigue.miner import miner_damage
from flexrobot_fatigue.woehler import cycles_to_failure

S355 = get_material("S355")


@pytest.mark.parametrize("name", ["S355", "42CrMo4", "EN AW-6082 T6"])
def test_fkm_boundaries_sit_at_their_stress_ratios_and_are_continuous(name):
    m = get_material(name)
    sw, M = m.sigma_W_pa, m.M_sigma
    b1, b2, b3 = fkm_region_boundaries(sw, M)
    for b in (b1, b2, b3):
        left, mid, right = endurance_amplitude(np.array([b * (1 - 1e-12) if b > 0 else b * (1 + 1e-12), b,
                                                         b * (1 + 1e-12) if b > 0 else b * (1 - 1e-12)]), m)
        assert left == pytest.approx(mid, rel=1e-9) and right == pytest.approx(mid, rel=1e-9)
    # R = -inf: sigma_max = 0, so sigma_a = -sigma_m; R = 0: sigma_min = 0, sigma_a = sigma_m;
    # R = 0.5: sigma_min = sigma_max / 2, so sigma_m = 3 sigma_a
    assert endurance_amplitude(b1, m) == pytest.approx(-b1, rel=1e-12)
    assert endurance_amplitude(b2, m) == pytest.approx(b2, rel=1e-12)
    assert b3 == pytest.approx(3 * endurance_amplitude(b3, m), rel=1e-12)


def test_fkm_region_values_and_slopes():
    sw, M = S355.sigma_W_pa, S355.M_sigma
    b1, b2, b3 = fkm_region_boundaries(sw, M)
    assert endurance_amplitude(0.0, S355) == sw                                 # R = -1
    assert endurance_amplitude(10 * b1, S355) == pytest.approx(sw / (1 - M))   # region I, flat
    assert endurance_amplitude(10 * b3, S355) == pytest.approx(sw * (3 + M) / (3 * (1 + M) ** 2))  # IV, flat
    x2 = np.array([0.2, 0.6]) * b2                                             # region II: slope -M
    y2 = endurance_amplitude(x2, S355)
    assert (y2[1] - y2[0]) / (x2[1] - x2[0]) == pytest.approx(-M, rel=1e-9)
    x3 = b2 + np.array([0.2, 0.7]) * (b3 - b2)                                 # region III: slope -M/3
    y3 = endurance_amplitude(x3, S355)
    assert (y3[1] - y3[0]) / (x3[1] - x3[0]) == pytest.approx(-M / 3, rel=1e-9)


def test_goodman_option():
    rm, sw = S355.R_m_pa, S355.sigma_W_pa
    assert endurance_amplitude(rm / 2, S355, "goodman") == pytest.approx(sw / 2)
    assert endurance_amplitude(-rm / 2, S355, "goodman") == sw         # no credit for compression
    assert endurance_amplitude(1.5 * rm, S355, "goodman") == 0.0
    with pytest.raises(UserError, match="unknown Haigh method"):
        endurance_amplitude(0.0, S355, "gerber")


def test_synthetic_woehler_line_and_miner_variants():
    sd, k, nd = 200e6, 5.0, 1e6
    assert cycles_to_failure(2 * sd, sd, k, nd) == pytest.approx(nd / 2 ** 5)
    assert cycles_to_failure(sd, sd, k, nd) == np.inf                        # at the knee: no damage
    assert cycles_to_failure(0.5 * sd, sd, k, nd, "original") == np.inf
    assert cycles_to_failure(0.5 * sd, sd, k, nd, "elementary") == pytest.approx(nd * 2 ** 5)
    assert cycles_to_failure(0.5 * sd, sd, k, nd, "haibach") == pytest.approx(nd * 2 ** 9)   # slope 2k - 1
    assert cycles_to_failure(1.7 * sd, sd, 4.5, nd) == pytest.approx(nd / 1.7 ** 4.5)        # non-integer k
    assert cycles_to_failure(1e6, 0.0, k, nd) == 0.0                          # no endurance left
    with pytest.raises(UserError, match="unknown Miner variant"):
        cycles_to_failure(1.0, 1.0, k, nd, "modified")


def test_miner_sum_of_counted_cycles():
    sm = np.array([0.0, 50e6, -30e6])
    sa = np.array([300e6, 250e6, 100e6])
    n = np.array([1.0, 0.5, 1.0])
    sw, M = S355.sigma_W_pa, S355.M_sigma
    expected = 1.0 * (300e6 / sw) ** 5 / 1e6 + 0.5 * (250e6 / (sw - M * 50e6)) ** 5 / 1e6   # third below limit
    assert miner_damage(sm, sa, n, S355) == pytest.approx(expected, rel=1e-12)


def test_shipped_materials_have_sources_and_fkm_values():
    mats = load_materials()
    assert {"S355", "42CrMo4", "EN AW-6082 T6"} <= set(mats)
    for name, (a_m, b_m, f_w) in {"S355": (0.35, -0.1, 0.45), "42CrMo4": (0.35, -0.1, 0.45),
                                  "EN AW-6082 T6": (1.0, -0.04, 0.30)}.items():
        m = mats[name]
        assert m.M_sigma == pytest.approx(fkm_mean_stress_sensitivity(m.R_m_pa, a_m, b_m), rel=1e-12)
        assert m.sigma_W_pa == pytest.approx(f_w * m.R_m_pa, rel=1e-12)
        assert "FKM" in m.source and "EN" in m.source
        assert m.R_e_pa < m.R_m_pa and m.G_pa < m.E_pa
        assert m.E_pa / (2 * m.G_pa) - 1 == pytest.approx(0.3, abs=0.02)   # Poisson's ratio of metals


def _write(tmp_path, doc):
    p = tmp_path / "mats.yaml"
    p.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc))
    return str(p)


def test_user_materials_file_and_its_errors(tmp_path):
    entry = {"E": 2.0e11, "G": 7.7e10, "density": 7800.0, "R_m": 600e6, "R_e": 400e6, "sigma_W": 270e6,
             "M_sigma": 0.11, "k": 5.0, "N_D": 1e6, "source": "test"}
    m = get_material("X", _write(tmp_path, {"materials": {"X": entry}}))
    assert m.sigma_W_pa == 270e6 and m.name == "X"
    cases = [
        ({"materials": {"X": {k: v for k, v in entry.items() if k != "N_D"}}}, "lacks key 'N_D'"),
        ({"materials": {"X": {**entry, "sigmaW": 1.0}}}, "unknown key 'sigmaW'"),
        ({"materials": {"X": {**entry, "R_m": "lots"}}}, "'R_m' is not a number"),
        ({"materials": {"X": {**entry, "M_sigma": 1.2}}}, r"'M_sigma' must be in \[0, 1\)"),
        ({"materials": {"X": {**entry, "E": -1.0}}}, "'E' must be > 0"),
        ({"X": entry}, "top-level mapping 'materials:'"),
        ("materials: [unclosed", "not valid YAML"),
    ]
    for doc, match in cases:
        with pytest.raises(UserError, match=match):
            load_materials(_write(tmp_path, doc))
    with pytest.raises(UserError, match="unknown material 'Y'"):
        get_material("Y", _write(tmp_path, {"materials": {"X": entry}}))
    with pytest.raises(UserError, match="not found"):
        load_materials(str(tmp_path / "nope.yaml"))
