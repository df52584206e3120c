"""`flexrobot fatigue`: the real command on CSV and MCAP inputs, its JSON, its table and its errors."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexrobot_fatigue.cli import main as fatigue_main
from flexrobot_fatigue.material import get_material

sys.path.insert(0, str(Path(__file__).parent))
from helpers import write_stress_mcap, write_string_mcap  # noqa: E402

FLEXROBOT = Path(sys.executable).parent / "flexrobot"
PER_PERIOD = 40


def run_cli(*args):
    cmd = [str(FLEXROBOT), "fatigue", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def _torsion(cycles, amp):
    k = np.arange(cycles * PER_PERIOD + 1)
    t = k * 1e-3
    return t, np.zeros_like(t), -amp * np.cos(2 * np.pi * k / PER_PERIOD)


def _csv(path, t, sigma, tau, header="t,sigma,tau"):
    lines = [header] + [f"{float(a)!r},{float(b)!r},{float(c)!r}" for a, b, c in zip(t, sigma, tau, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _expected_torsion_damage(material, cycles, tau_a):
    # pure torsion, zero mean: critical plane 0 deg, Tresca sigma_a = 2 tau_a, FKM sigma_D,a*(0) = sigma_W
    return cycles * (2 * tau_a / material.sigma_W_pa) ** material.k / material.N_D


def test_csv_json_against_hand_computed_damage(tmp_path):
    t, sigma, tau = _torsion(25, 150e6)
    path = _csv(tmp_path / "torsion.csv", t, sigma, tau)
    res = run_cli(path, "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert list(doc) == ["periodic", "t_cycle_s", "task_cycles", "transient_change", "warnings", "points"]
    assert doc["periodic"] is False and doc["t_cycle_s"] is None and doc["warnings"] == []   # a CSV: history
    assert len(doc["points"]) == 1
    p = doc["points"][0]
    assert set(p) == {"name", "material", "damage", "critical_angle_deg", "t_task_s", "lifetime_h", "cycles",
                      "sigma_v_max_pa", "static"}
    assert p["static"] == "ok" and p["sigma_v_max_pa"] == pytest.approx(3 ** 0.5 * 150e6, rel=1e-12)
    s355 = get_material("S355")                        # the default material
    d = _expected_torsion_damage(s355, 25, 150e6)
    assert p["name"] == "torsion"
    assert p["damage"] == pytest.approx(d, rel=1e-9)
    assert p["critical_angle_deg"] in (0.0, 90.0)
    assert p["t_task_s"] == pytest.approx(t[-1] - t[0])
    assert p["lifetime_h"] == pytest.approx((t[-1] - t[0]) / d / 3600, rel=1e-9)
    assert p["cycles"] == pytest.approx(25.0)


def test_table_shows_infinite_life_and_material_option(tmp_path):
    t, sigma, tau = _torsion(5, 60e6)                  # 2 tau_a = 120 MPa < sigma_W of every material
    path = _csv(tmp_path / "low.csv", t, sigma, tau)
    res = run_cli(path, "--material", "EN AW-6082 T6", "--angles", "0:180:5")
    assert res.returncode == 0, res.stderr
    assert "infinite" in res.stdout and "EN AW-6082 T6" in res.stdout and "36 cutting planes" in res.stdout
    al = get_material("EN AW-6082 T6")                 # 87 MPa endurance: the aluminium does take damage
    res = run_cli(path, "--material", "EN AW-6082 T6", "--json")
    assert json.loads(res.stdout)["points"][0]["damage"] == pytest.approx(
        _expected_torsion_damage(al, 5, 60e6), rel=1e-9)


def test_mcap_points_use_their_metadata_materials(tmp_path):
    t, _, tau = _torsion(10, 150e6)
    t_ns = np.round(t * 1e9).astype(np.int64)
    both = np.c_[tau, tau]
    path = tmp_path / "run.mcap"
    write_stress_mcap(path, t_ns, np.zeros_like(both), both, ["link1.root.c1", "link2.root.c1"],
                      materials={"link1.root.c1": "S355", "link2.root.c1": "42CrMo4"})
    res = run_cli(path, "--json")
    assert res.returncode == 0, res.stderr
    pts = {p["name"]: p for p in json.loads(res.stdout)["points"]}
    assert list(pts) == ["link1.root.c1", "link2.root.c1"]
    assert pts["link1.root.c1"]["damage"] == pytest.approx(
        _expected_torsion_damage(get_material("S355"), 10, 150e6), rel=1e-9)
    assert pts["link2.root.c1"]["damage"] == 0.0            # 300 MPa < 495 MPa for 42CrMo4
    assert pts["link2.root.c1"]["lifetime_h"] is None


def test_truncated_mcap_needs_allow_truncated(tmp_path):
    t, _, tau = _torsion(40, 150e6)
    full = tmp_path / "full.mcap"
    write_stress_mcap(full, np.round(t * 1e9).astype(np.int64), np.zeros_like(tau), tau, ["p"], batch=20,
                      chunk_size=1024)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size * 2 // 3])
    res = run_cli(cut)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.startswith("flexrobot: error:") and "truncated" in res.stderr
    assert res.stderr.count("\n") == 1
    res = run_cli(cut, "--allow-truncated", "--json")
    assert res.returncode == 0, res.stderr
    assert "truncated" in res.stderr and "stress messages" in res.stderr
    p = json.loads(res.stdout)["points"][0]
    assert 0 < p["t_task_s"] < t[-1]


def test_foreign_mcap_is_one_line_error(tmp_path):
    path = tmp_path / "other.mcap"
    write_string_mcap(path)
    res = run_cli(path)
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "no /flexrobot/stress topic" in res.stderr and "Traceback" not in res.stderr


CSV_ERRORS = [
    ("t,sigma\n0,1\n", "lacks column 'tau'"),
    ("t,sigma,tau,x\n0,1,2,3\n", "exactly t,sigma,tau"),
    ("t,sigma,tau\n0,1,2\n0.001,abc,3\n", "line 3: sigma is not a number: 'abc'"),
    ("t,sigma,tau\n0,1,2\n0.001,nan,3\n", "line 3: sigma is nan"),
    ("t,sigma,tau\n0,1,2\n0.001,1,inf\n", "line 3: tau is inf"),
    ("t,sigma,tau\n0,1,2\n0.002,1,2\n0.001,1,2\n", "line 4: time 0.001 s does not increase"),
    ("t,sigma,tau\n0,1,2\n0.001,1\n", "line 3 has 2 cells"),
    ("", "is empty"),
    ("t,sigma,tau\n", "no data lines"),
]


@pytest.mark.parametrize("text, message", CSV_ERRORS)
def test_csv_errors_in_process(tmp_path, capsys, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    assert fatigue_main(["fatigue", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("flexrobot: error: ") and message in err and err.count("\n") == 1


def test_errors_through_the_real_command(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,sigma,tau\n0,1,2\n0.001,x,3\n")
    good = _csv(tmp_path / "good.csv", *_torsion(2, 1e8))
    for args, message in [((bad,), "line 3: sigma is not a number"),
                          ((good, "--material", "unobtainium"), "unknown material 'unobtainium'"),
                          ((good, "--angles", "0:90"), "START:STOP:STEP"),
                          ((good, "--materials", tmp_path / "none.yaml"), "not found"),
                          ((tmp_path / "missing.csv",), "not found")]:
        res = run_cli(*args)
        assert res.returncode == 2, (args, res.stdout)
        assert res.stderr.startswith("flexrobot: error:") and message in res.stderr, res.stderr
        assert "Traceback" not in res.stderr and res.stderr.count("\n") == 1
