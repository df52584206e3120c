"""Duty cycle of several load cases (issue 13): d = sum s_i D_i / t_i, L = 1 / max_p d_p."""

import json
import math
import subprocess

import numpy as np
import pytest
from conftest import VENV_BIN

from flexrobot_common.errors import UserError
from flexrobot_fatigue.duty_cycle import CaseShare, check_shares, mixed_lifetime, parse_case_argument
from flexrobot_sim.cli import main

FLEXROBOT = str(VENV_BIN / "flexrobot")
MATERIAL = "EN AW-6082 T6"          # sigma_W 87 MPa, k 5, N_D 1e6 (config/materials.yaml)
T_S = 10.0


def constant_amplitude_csv(path, amp_pa):
    """sigma = amp cos(2 pi t) over 10 whole periods: 10 rainflow cycles of amplitude amp, mean 0."""
    t = np.linspace(0.0, T_S, 2001)
    rows = np.column_stack([t, amp_pa * np.cos(2 * np.pi * t), 0 * t])
    np.savetxt(path, rows, delimiter=",", header="t,sigma,tau", comments="")
    return path


def closed_form_damage(amp_pa):
    """Tresca on the 45 deg plane: sigma_a = amp; Woehler N = N_D (sigma_a / sigma_W)^-k."""
    return 10 * (amp_pa / 87e6) ** 5 / 1e6


def fatigue_json(capsys, *args):
    code = main(["fatigue", *args, "--material", MATERIAL, "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    return json.loads(out.out)


@pytest.fixture
def csvs(tmp_path):
    return (str(constant_amplitude_csv(tmp_path / "a.csv", 120e6)),
            str(constant_amplitude_csv(tmp_path / "b.csv", 150e6)))


def test_mixed_lifetime_closed_form(csvs, capsys):
    a, b = csvs
    D_a, D_b = closed_form_damage(120e6), closed_form_damage(150e6)
    single_a = fatigue_json(capsys, a)["points"][0]
    assert single_a["damage"] == pytest.approx(D_a, rel=1e-12)
    mix = fatigue_json(capsys, "--case", f"{a}:0.7", "--case", f"{b}:0.3")
    expected_h = 1.0 / (0.7 * D_a / T_S + 0.3 * D_b / T_S) / 3600.0
    assert mix["lifetime_h"] == pytest.approx(expected_h, rel=1e-12)
    (point,) = mix["points"]
    assert point["damage_rate_per_h"] == pytest.approx((0.7 * D_a + 0.3 * D_b) / T_S * 3600, rel=1e-12)
    assert [c["share"] for c in point["cases"]] == [0.7, 0.3]
    # between the two single-case lifetimes
    assert T_S / D_b / 3600 < mix["lifetime_h"] < T_S / D_a / 3600


def test_share_one_is_the_single_case_bit_for_bit(csvs, capsys):
    a, b = csvs
    single = fatigue_json(capsys, a)["points"][0]["lifetime_h"]
    assert fatigue_json(capsys, "--case", f"{a}:1")["lifetime_h"] == single
    assert fatigue_json(capsys, "--case", f"{a}:1", "--case", f"{b}:0")["lifetime_h"] == single


def test_mixed_lifetime_function():
    assert mixed_lifetime([0.5, 0.5], [10.0, math.inf]) == 20.0
    assert mixed_lifetime([1.0, 0.0], [7.0, 1.0]) == 7.0
    assert mixed_lifetime([0.5, 0.5], [math.inf, math.inf]) == math.inf
    assert mixed_lifetime([0.25, 0.75], [1.0, 3.0]) == pytest.approx(1 / (0.25 + 0.25), rel=1e-15)
    shares, lives = [0.2, 0.3, 0.5], [3.0, 5.0, 11.0]
    assert mixed_lifetime(shares, lives) == pytest.approx(1 / sum(s / L for s, L in zip(shares, lives, strict=True)), rel=1e-14)


@pytest.mark.parametrize("cases, needle", [
    ([CaseShare("a", 0.7), CaseShare("b", 0.2)], "the shares sum to 0.9, not 1"),
    ([CaseShare("a", 0.5), CaseShare("a", 0.5)], "appears twice"),
    ([CaseShare("a", 1.2), CaseShare("b", -0.2)], "must be a number in [0, 1]"),
    ([], "no load case"),
])
def test_bad_shares(cases, needle):
    with pytest.raises(UserError, match=None) as err:
        check_shares(cases)
    assert needle in str(err.value)


def test_shares_within_tolerance_pass():
    check_shares([CaseShare("a", 0.1), CaseShare("b", 0.2), CaseShare("c", 0.7 + 5e-10)])


@pytest.mark.parametrize("text", ["run.mcap", "run.mcap:x", ":0.5", "run.mcap:1.5", "run.mcap:nan"])
def test_bad_case_argument(text):
    with pytest.raises(UserError):
        parse_case_argument(text)


@pytest.mark.parametrize("args, needle", [
    (["--case", "A:0.7", "--case", "B:0.2"], "the shares sum to 0.9, not 1"),
    (["--case", "A:0.7x"], "is not a number"),
    (["A", "--case", "A:1"], "either INPUT or one or more --case"),
    ([], "either INPUT or one or more --case"),
])
def test_bad_cases_on_the_command_line_are_one_line_exit_2(csvs, args, needle):
    args = [{"A": csvs[0], "A:0.7": f"{csvs[0]}:0.7", "B:0.2": f"{csvs[1]}:0.2", "A:1": f"{csvs[0]}:1",
             "A:0.7x": f"{csvs[0]}:0.7x"}.get(a, a) for a in args]
    out = subprocess.run([FLEXROBOT, "fatigue", *args], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.startswith("flexrobot: error:") and out.stderr.count("\n") == 1, out.stderr
    assert needle in out.stderr
