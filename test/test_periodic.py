"""The periodic steady state of the load case (issue 17) and the fatigue input checks of issue 18.

- the closed rainflow count of one period (rotated to its maximum) against the `rainflow` 3.2.0
  package on the rotated, closed period, on random signals;
- a two-level block repeated: the closed-form damage per block;
- the thinnest default design lives the same (within 1 %) from 1, 2 and 5 simulated cycles in the
  study's real path (simulate -> run MCAP -> fatigue stage);
- `flexrobot fatigue` on a run MCAP: periodic by default, --no-periodic the whole history, a CSV
  with --periodic as one period; the fatigue node's live estimate equals it;
- a CSV of 1 or 2 rows, stresses beyond R_e / R_m, --json into a closed pipe or a full disk.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rainflow

from flexrobot_fatigue.accumulator import _cycle, analyse_point
from flexrobot_fatigue.cutting_plane import plane_coefficients
from flexrobot_fatigue.haigh import haigh_code
from flexrobot_fatigue.material import get_material
from flexrobot_fatigue.periodic import PeriodicEstimate, analyse_period, last_cycle
from flexrobot_fatigue.woehler import miner_code

FLEXROBOT = Path(sys.executable).parent / "flexrobot"
THIN = {"links.1.section.t": 0.001, "links.2.section.t": 0.001}
SHORT_MOVE = {"trajectory.waypoints": [[0.0, 0.3, -0.6], [0.5, 0.5, -0.9]], "trajectory.dwell": 0.1}


def run_cli(*args, **kw):
    return subprocess.run([str(FLEXROBOT), "fatigue", *map(str, args)], capture_output=True, text=True,
                          timeout=300, **kw)


def _csv(path, t, sigma, tau):
    rows = ["t,sigma,tau"] + [f"{a!r},{b!r},{c!r}" for a, b, c in zip(map(float, t), map(float, sigma),
                                                                     map(float, tau), strict=True)]
    path.write_text("\n".join(rows) + "\n")
    return path


def _reference_damage(x, material, miner):
    """Independent count: the `rainflow` package on x rotated to its maximum and closed by it (every
    cycle of a repeated block is full; the package counts the last as two halves)."""
    k = int(np.argmax(x))
    closed = np.concatenate([x[k:], x[:k], x[k:k + 1]])
    D = C = 0.0
    for rng, mean, count, _, _ in rainflow.extract_cycles(closed):
        d, _u = _cycle(mean + rng / 2, mean - rng / 2, material.sigma_W_pa, material.M_sigma, material.R_m_pa,
                       material.k, material.N_D, haigh_code("fkm"), miner_code(miner))
        D += count * d
        C += count
    return D, C


@pytest.mark.parametrize("miner", ["original", "elementary", "haibach"])
def test_closed_count_equals_the_rainflow_package_on_the_rotated_period(miner):
    mat = get_material("S355")
    rng = np.random.default_rng(17)
    angles = np.array([0.0, 31.0, 77.0, 133.0])
    a, b = plane_coefficients(angles)
    for trial in range(120):
        n = int(rng.integers(3, 80))
        sigma = rng.normal(0.0, 250e6, n) + (60e6 if trial % 2 else 0.0)
        tau = rng.normal(0.0, 90e6, n)
        if trial % 5 == 0:
            sigma = np.round(sigma / 1e8) * 1e8         # plateaus and repeated extremes
        res = analyse_period(sigma, tau, mat, t_cycle_s=2.0, angles_deg=angles, miner=miner)
        for p in range(angles.size):
            D, C = _reference_damage(a[p] * sigma + b[p] * tau, mat, miner)
            assert res.damage_per_plane[p] == pytest.approx(D, rel=1e-12, abs=0.0), (trial, p)
            assert res.cycles_per_plane[p] == C                  # whole cycles only: no residue is left
            assert C == int(C)
        # where the period starts does not matter
        shift = int(rng.integers(1, n))
        rolled = analyse_period(np.roll(sigma, shift), np.roll(tau, shift), mat, t_cycle_s=2.0, angles_deg=angles,
                                miner=miner)
        np.testing.assert_allclose(rolled.damage_per_plane, res.damage_per_plane, rtol=1e-12, atol=0.0)


def _two_level_block(a1, n1, a2, n2, per_segment=10):
    """Pure torsion, one block: -a2, n1 x (+a1, -a1), then +a2, (-a2, +a2) x (n2 - 1), linear between
    reversals. Repeated, it holds n1 cycles of amplitude a1 and n2 of a2 per block, all at zero mean."""
    rev = [-a2] + [a1, -a1] * n1 + [a2] + [-a2, a2] * (n2 - 1)
    closed = rev + [rev[0]]
    seg = [np.linspace(closed[i], closed[i + 1], per_segment, endpoint=False) for i in range(len(rev))]
    return np.concatenate(seg)


def test_two_level_block_gives_the_closed_form_damage_per_block(tmp_path):
    mat = get_material("S355")
    a1, n1, a2, n2 = 150e6, 3, 190e6, 2             # tau amplitudes: 2 tau_a = 300, 380 MPa > sigma_W
    tau = _two_level_block(a1, n1, a2, n2)
    sigma = np.zeros_like(tau)
    # pure torsion at zero mean: critical plane 0 deg, Tresca sigma_a = 2 tau_a, FKM sigma_D,a*(0) = sigma_W
    per_block = sum(n * (2 * amp / mat.sigma_W_pa) ** mat.k / mat.N_D for amp, n in ((a1, n1), (a2, n2)))
    res = analyse_period(sigma, tau, mat, t_cycle_s=1.0, angles_deg=[0.0, 45.0, 90.0, 135.0])
    assert res.damage == pytest.approx(per_block, rel=1e-12)
    assert res.cycles == n1 + n2 and res.lifetime_s == pytest.approx(1.0 / per_block, rel=1e-12)
    # a history of K blocks counts K blocks up to the residue, less than one block
    dt = 1e-3
    for K in (1, 4, 16):
        hist = np.tile(tau, K)
        h = analyse_point(np.arange(hist.size) * dt, np.zeros_like(hist), hist, mat, angles_deg=[0.0])
        assert abs(h.damage - K * per_block) < per_block
    one = analyse_point(np.arange(tau.size) * dt, sigma, tau, mat, angles_deg=[0.0])
    assert abs(one.damage - per_block) > 0.05 * per_block       # why one block alone is not the answer

    # the same through the command: a CSV with --periodic is one period, t_cycle = n dt
    t = np.arange(tau.size) * dt
    path = _csv(tmp_path / "block.csv", t, sigma, tau)
    done = run_cli(path, "--periodic", "--json", "--angles", "0:180:45")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc["periodic"] is True and doc["t_cycle_s"] == pytest.approx(tau.size * dt, rel=1e-12)
    p = doc["points"][0]
    assert p["damage"] == pytest.approx(per_block, rel=1e-12)
    assert p["lifetime_h"] == pytest.approx(tau.size * dt / per_block / 3600, rel=1e-12)
    done = run_cli(path, "--json", "--angles", "0:180:45")          # a CSV is a history unless asked
    assert json.loads(done.stdout)["periodic"] is False
    assert json.loads(done.stdout)["points"][0]["damage"] == pytest.approx(one.damage, rel=1e-12)


def _thin_lifetime(tmp_path, cycles):
    """The study's path for one configuration: evaluate (simulate, write the run) and the fatigue stage."""
    from flexrobot_sim.study.evaluate import evaluate
    from flexrobot_sim.study.fatigue_stage import fatigue_task

    task = dict(c=1, params=dict(THIN), overrides=dict(THIN), robot_path=None, out_dir=str(tmp_path),
                mcap=f"runs/c{cycles}.mcap", cycles=cycles, rate_hz=None)
    row = evaluate(task)
    assert row["status"] == "ok", row["status"]
    fat = fatigue_task(dict(c=1, out_dir=str(tmp_path), mcap=row["mcap"], point_materials=row["point_materials"],
                            angles_deg=(0.0, 180.0, 1.0), haigh="fkm", miner="original"))
    assert fat["status"] == "ok", fat["status"]
    assert fat["periodic"] is True and fat["transient_change"] < 0.01
    return fat["lifetime_s"], fat


def test_thinnest_default_design_lives_the_same_from_1_2_and_5_cycles(tmp_path):
    lives = {n: _thin_lifetime(tmp_path, n) for n in (1, 2, 5)}
    ref = lives[5][0]
    assert math.isfinite(ref) and ref > 0
    for life, fat in lives.values():
        assert life == pytest.approx(ref, rel=0.01), {k: v[0] / 3600 for k, v in lives.items()}
        crit = next(p for p in fat["points"] if p["name"] == fat["critical_point"])
        assert crit["t_task_s"] == pytest.approx(3.1708, rel=1e-3)      # one task cycle is analysed
        assert crit["static"] == "ok"


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A short move of the default robot, 3 task cycles, written as the run MCAP."""
    from flexrobot_sim.bag import write_run_mcap
    from flexrobot_sim.robot import load_robot
    from flexrobot_sim.simulate import simulate

    res = simulate(load_robot(None, SHORT_MOVE), cycles=3, rate_hz=500.0)
    path = tmp_path_factory.mktemp("run") / "run.mcap"
    write_run_mcap(str(path), res)
    return path, res


def test_run_mcap_is_periodic_by_default_and_whole_history_on_request(short_run):
    path, res = short_run
    idx, t_cycle = last_cycle(res.t_s, res.cycle_end_s)
    assert t_cycle == pytest.approx(res.cycle_end_s[-1] - res.cycle_end_s[-2], rel=1e-12)
    angles = np.arange(0.0, 180.0, 1.0)
    done = run_cli(path, "--json")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc["periodic"] is True and doc["task_cycles"] == 3 and doc["t_cycle_s"] == pytest.approx(t_cycle)
    hist = json.loads(run_cli(path, "--json", "--no-periodic").stdout)
    assert hist["periodic"] is False
    for j, (p, ph) in enumerate(zip(doc["points"], hist["points"], strict=True)):
        mat = get_material(res.point_materials[p["name"]])
        want = analyse_period(res.sigma_pa[idx, j], res.tau_pa[idx, j], mat, t_cycle_s=t_cycle, angles_deg=angles)
        assert p["damage"] == pytest.approx(want.damage, rel=1e-9, abs=1e-300)
        whole = analyse_point(res.t_s, res.sigma_pa[:, j], res.tau_pa[:, j], mat, angles_deg=angles)
        assert ph["damage"] == pytest.approx(whole.damage, rel=1e-9, abs=1e-300)
        assert ph["t_task_s"] == pytest.approx(res.t_s[-1] - res.t_s[0])


def test_fatigue_node_live_estimate_is_the_last_cycle_periodic(short_run):
    """FatigueAnalysis fed in message-sized chunks with the cycle ends: after each cycle end its
    estimate is that cycle's periodic damage (what `flexrobot fatigue` gives for the run)."""
    from flexrobot_fatigue.nodes.fatigue_node import FatigueAnalysis

    _, res = short_run
    core = FatigueAnalysis(miner="original")
    core.point_materials = dict(res.point_materials)
    core._new_run(res.stress_point_names)
    t_ns = np.rint(res.t_s * 1e9).astype(np.int64)
    ends = [int(round(e * 1e9)) for e in res.cycle_end_s]
    for lo in range(0, t_ns.size, 37):
        sl = slice(lo, lo + 37)
        core.feed(res.stress_point_names, t_ns[sl], res.sigma_pa[sl], res.tau_pa[sl])
        while ends and t_ns[sl][-1] >= ends[0]:
            core.close_cycle(ends.pop(0))
    assert core.periodic.cycles == 3
    est = core.estimate()
    idx, t_cycle = last_cycle(t_ns * 1e-9, np.array(res.cycle_end_s))
    for j, p in enumerate(res.stress_point_names):
        want = analyse_period(res.sigma_pa[idx, j], res.tau_pa[idx, j], get_material(res.point_materials[p]),
                              t_cycle_s=t_cycle, angles_deg=core.angles_deg)
        assert est[p].damage == pytest.approx(want.damage, rel=1e-12, abs=1e-300)
        assert est[p].t_task_s == pytest.approx(t_cycle, rel=1e-9)      # (cycle ends in integer ns)
    # the history is still there for the diagnostics' consumed damage
    assert core.results()[res.stress_point_names[0]].t_task_s == pytest.approx(res.t_s[-1] - res.t_s[0])


def test_periodic_estimate_holds_bounded_memory_without_cycle_ends(monkeypatch):
    from flexrobot_fatigue import periodic

    monkeypatch.setattr(periodic, "MAX_HELD_SAMPLES", 100)
    est = PeriodicEstimate(angles_deg=[0.0])
    for k in range(50):
        t = np.arange(10) * 1e-3 + k * 1e-2
        est.feed(["p"], t, np.zeros((10, 1)), np.sin(t)[:, None])
    assert est._held <= 110
    assert est.cycle_end(0.5, lambda p: get_material("S355")) == {}      # a cycle it could not hold


@pytest.mark.parametrize("rows", [1, 2])
def test_csv_of_one_or_two_rows_is_an_error(tmp_path, rows):
    path = _csv(tmp_path / "short.csv", np.arange(rows) * 1e-3, np.full(rows, 1e8), np.zeros(rows))
    done = run_cli(path)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert done.stderr.startswith("flexrobot: error:") and "at least 3 samples" in done.stderr
    assert done.stdout == ""


def test_stresses_beyond_R_e_and_R_m_are_reported(tmp_path):
    mat = get_material("S355")
    t = np.arange(41) * 1e-3
    wave = np.cos(2 * np.pi * np.arange(41) / 20)
    # 3e30 Pa fails statically; 0.5 (R_e + R_m) yields; both say so instead of only a huge D
    for amp, verdict, word in ((3e30, "fails", "fails statically"), (0.5 * (mat.R_e_pa + mat.R_m_pa), "yields",
                                                                     "yields")):
        path = _csv(tmp_path / f"{verdict}.csv", t, amp * wave, np.zeros_like(t))
        done = run_cli(path, "--json")
        assert done.returncode == 0, done.stderr
        doc = json.loads(done.stdout)
        p = doc["points"][0]
        assert p["static"] == verdict and p["sigma_v_max_pa"] == pytest.approx(amp, rel=1e-12)
        assert any(word in w for w in doc["warnings"]) and word in done.stderr and "Traceback" not in done.stderr
        if verdict == "fails":
            assert p["lifetime_h"] == 0.0                # it breaks at the first load
        table = run_cli(path)
        assert table.returncode == 0 and f"({word})" in table.stdout and word in table.stderr


def test_json_into_a_closed_pipe_or_a_full_disk(tmp_path):
    path = _csv(tmp_path / "s.csv", np.arange(41) * 1e-3, np.zeros(41), 150e6 * np.cos(np.arange(41) / 3))
    pipe = subprocess.run(f"'{FLEXROBOT}' fatigue --json '{path}' | head -c 1", shell=True, capture_output=True,
                          text=True, timeout=120)
    assert pipe.stdout == "{" and "Traceback" not in pipe.stderr and "BrokenPipe" not in pipe.stderr
    with open("/dev/full", "w") as full:
        done = subprocess.run([str(FLEXROBOT), "fatigue", "--json", str(path)], stdout=full,
                              stderr=subprocess.PIPE, text=True, timeout=120)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert done.stderr.startswith("flexrobot: error:") and done.stderr.count("\n") == 1


def test_study_note_names_static_failure_and_a_live_transient():
    from flexrobot_sim.study.results import fatigue_note

    ok = dict(name="a", static="ok", sigma_v_max_pa=1e8, transient_change=1e-4)
    assert fatigue_note([ok]) is None
    note = fatigue_note([ok, dict(name="b", static="fails", sigma_v_max_pa=5e8, transient_change=1e-4),
                         dict(name="c", static="yields", sigma_v_max_pa=3e8, transient_change=1e-4)])
    assert "fails statically (von Mises > R_m) at b: 500 MPa" in note and "yields (von Mises > R_e) at c" in note
    assert "warm-up" in fatigue_note([dict(ok, transient_change=0.05)])


def test_stresses_near_the_float_limit_stay_valid_json(tmp_path):
    k = np.arange(41)
    path = _csv(tmp_path / "huge.csv", k * 1e-3, 1.7e308 * np.cos(2 * np.pi * k / 20), 1.7e308 * np.sin(k))
    for extra in ((), ("--periodic",)):
        done = run_cli(path, "--json", *extra)
        assert done.returncode == 0 and "Traceback" not in done.stderr and "RuntimeWarning" not in done.stderr
        p = json.loads(done.stdout)["points"][0]
        assert p["static"] == "fails" and p["lifetime_h"] == 0.0
        assert p["damage"] is None and p["sigma_v_max_pa"] is None        # overflowed: no number to give
