"""The design study on the real simulator: a small study killed and resumed (subprocess), the
Dask path, and the default study of the paper's section 5 with the shape of its Figs. 4 and 5.

The small study uses a short move of the default robot (a few tenths of a second per
configuration); the default study runs once for the module (module-scoped fixture).
"""

import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import committed_configs

from flexrobot_fatigue.material import get_material
from flexrobot_sim.cli import main
from flexrobot_sim.robot import load_robot
from flexrobot_sim.simulate import simulate
from flexrobot_sim.study.results import read_csv
from flexrobot_sim.study.runner import Progress, run_study
from flexrobot_sim.study.spec import load_study

K1, K2 = "links.1.section.t", "links.2.section.t"
REPO = Path(__file__).resolve().parent.parent
SHORT_MOVE = {"trajectory.waypoints": [[0.0, 0.3, -0.6], [0.5, 0.5, -0.9]], "trajectory.dwell": 0.1}


def small_study(tmp_path) -> Path:
    """2 x 3 grid; t2 = 17.5 mm is not a valid wall (a/2): that configuration fails and is recorded."""
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump({"study": {
        "name": "small", "set": SHORT_MOVE,
        "parameters": [{"key": K1, "label": "t1", "unit": "mm", "values": [0.002, 0.004]},
                       {"key": K2, "label": "t2", "unit": "mm", "values": [0.002, 0.004, 0.0175]}],
        "reference": {K1: 0.004, K2: 0.004}, "fatigue": {"required_life_h": 1000.0}}}))
    return path


@pytest.fixture(scope="module")
def small_reference(tmp_path_factory):
    """The small study, uninterrupted, on a local pool of 2."""
    tmp = tmp_path_factory.mktemp("small")
    study = small_study(tmp)
    run = run_study(load_study(study), tmp / "ref", workers=2, progress=Progress(enabled=False))
    return study, run


def test_small_study_rows(small_reference):
    study, run = small_reference
    rows = {int(r["c"]): r for r in read_csv(run.csv_path)}
    assert sorted(rows) == [1, 2, 3, 4, 5, 6]
    for c in (5, 6):
        assert rows[c]["status"].startswith("error: UserError: ") and "0.0175" in rows[c]["status"]
        assert rows[c]["mass_kg"] == "" and rows[c]["pareto"] == "0"
    for c in (1, 2, 3, 4):
        assert rows[c]["status"] == "ok" and (run.out_dir / "runs" / f"c0{c}.mcap").stat().st_size > 0
        robot = load_robot(None, {**SHORT_MOVE, K1: float(rows[c][K1]), K2: float(rows[c][K2])})
        assert float(rows[c]["mass_kg"]) == pytest.approx(robot.mass_kg, rel=1e-12)
    assert float(rows[4]["J_m_percent"]) == 0.0                   # c=4 is the reference t1 = t2 = 4 mm


def test_kill_and_resume_reproduces_the_uninterrupted_run(small_reference, tmp_path):
    study, ref = small_reference
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "flexrobot_sim.cli", "study", str(study), "-o", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    committed, deadline = 0, time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            committed = committed_configs(out, 1.0)
            if committed >= 1:
                break
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)        # the study, its forkserver and its workers
        proc.wait()
    assert 1 <= committed and committed_configs(out, 1.0) < 6, "the kill must land mid-study"
    code = main(["study", str(study), "-o", str(out), "--resume", "--workers", "1"])
    assert code == 0
    con = sqlite3.connect(out / "study.sqlite")
    assert con.execute("SELECT count(*) FROM configs").fetchone()[0] == 6
    con.close()
    assert (out / "results.csv").read_text() == ref.csv_path.read_text()
    assert not list((out / "runs").glob(".*.part"))




def test_dask_local_cluster_matches_the_local_pool(small_reference, tmp_path):
    from distributed import LocalCluster

    study, ref = small_reference
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        run = run_study(load_study(study), tmp_path / "dask", scheduler=cluster.scheduler_address,
                        progress=Progress(enabled=False))
    assert run.evaluated_now == 6
    assert run.csv_path.read_text() == ref.csv_path.read_text()


# --- the default study (paper section 5) -------------------------------------------------------------
@pytest.fixture(scope="module")
def default_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("default") / "study"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["study", "-o", str(out), "--workers", "2"])
    assert code == 0
    rows = read_csv(out / "results.csv")
    return out, rows, buf.getvalue()


def _grid(rows, column):
    """6 x 6 array [k1, k2] of a column (k1 indexes t1)."""
    a = np.full((6, 6), np.nan)
    for r in rows:
        c = int(r["c"]) - 1
        a[c % 6, c // 6] = float(r[column]) if r[column] not in ("", "inf") else (math.inf if r[column] else np.nan)
    return a


def test_default_study_all_36_evaluated_and_numbered(default_study):
    out, rows, printed = default_study
    assert [int(r["c"]) for r in rows] == list(range(1, 37))
    assert all(r["status"] == "ok" for r in rows)
    t1, t2 = _grid(rows, K1), _grid(rows, K2)
    values = np.arange(1, 7) * 1e-3
    assert np.allclose(t1, values[:, None]) and np.allclose(t2, values[None, :])
    assert [int(r["c"]) for r in rows if float(r[K1]) == 0.001] == [1, 7, 13, 19, 25, 31]
    assert float(rows[21]["J_m_percent"]) == 0.0                      # c=22: the reference t1 = t2 = 4 mm
    assert len(list((out / "runs").glob("c*.mcap"))) == 36
    chosen = [r for r in rows if r["chosen"] == "1"]
    assert len(chosen) == 1
    assert f"chosen design: c={chosen[0]['c']} " in printed and f"report: {out / 'report.md'}" in printed


def test_default_mass_criterion_is_closed_form(default_study):
    """m(p) = tube masses rho L (a^2 - (a - 2t)^2) + the housings carried by the links (README)."""
    out, rows, _ = default_study
    robot = load_robot()
    carried = sum(j.housing.mass_kg for j in robot.joints[robot.links[0].joint + 1:])
    links = [(lk.length_m, lk.material.density_kg_m3) for lk in robot.links]
    a = 0.035

    def mass(t1, t2):
        return carried + sum(rho * L * (a ** 2 - (a - 2 * t) ** 2) for (L, rho), t in zip(links, (t1, t2), strict=True))

    m0 = mass(0.004, 0.004)
    for r in rows:
        m = mass(float(r[K1]), float(r[K2]))
        assert float(r["mass_kg"]) == pytest.approx(m, rel=1e-9)
        assert float(r["J_m_percent"]) == pytest.approx((m / m0 - 1) * 100, rel=1e-9, abs=1e-9)


def test_default_candidate_lifetime_matches_a_direct_analysis(default_study):
    """The shortest-lived candidate's lifetime equals Algorithm 2 on a fresh simulation of it: the
    last of 1 + DEFAULT_WARMUP_CYCLES task cycles as the periodic steady state."""
    from flexrobot_fatigue.periodic import analyse_period, last_cycle
    from flexrobot_sim.study.spec import DEFAULT_WARMUP_CYCLES

    out, rows, _ = default_study
    cand = min((r for r in rows if r["pareto"] == "1"), key=lambda r: float(r["lifetime_h"]))
    res = simulate(load_robot(None, {K1: float(cand[K1]), K2: float(cand[K2])}), cycles=1 + DEFAULT_WARMUP_CYCLES)
    idx, t_cycle = last_cycle(res.t_s, res.cycle_end_s)
    lives = [analyse_period(res.sigma_pa[idx, j], res.tau_pa[idx, j], get_material(res.point_materials[p]),
                            t_cycle_s=t_cycle).lifetime_s
             for j, p in enumerate(res.stress_point_names)]
    if math.isinf(min(lives)):
        assert cand["lifetime_h"] == "inf"
    else:
        assert float(cand["lifetime_h"]) == pytest.approx(min(lives) / 3600, rel=1e-9)
        assert cand["critical_point"] == res.stress_point_names[int(np.argmin(lives))]


def test_default_outputs(default_study):
    out, rows, _ = default_study
    text = (out / "report.md").read_text()
    chosen = next(r for r in rows if r["chosen"] == "1")
    assert f"**c={chosen['c']} (t1 = " in text
    for f in ("configuration_matrix.png", "pareto_front.png", "lifetime.png"):
        assert (out / "figures" / f).stat().st_size > 10_000 and f"](figures/{f})" in text


# --- what the default robot must show (paper Fig. 4 and Fig. 5) ------------------------------------------
def test_thicker_second_link_is_dominated(default_study):
    _, rows, _ = default_study
    above = [r for r in rows if float(r[K2]) > float(r[K1])]
    assert len(above) == 15
    assert all(r["pareto"] == "0" for r in above), [r["c"] for r in above if r["pareto"] == "1"]


def test_thin_first_link_raises_oscillation_steeply(default_study):
    """Fig. 4: the groups of constant t1 (1-7-13-19-25-31, ...) lie on lines that rise (J_osc grows
    with t2, the mass the first link carries) and get steeper as t1 decreases."""
    _, rows, _ = default_study
    josc, jm = _grid(rows, "J_osc_m"), _grid(rows, "J_m_percent")
    slopes = np.array([np.polyfit(jm[k1], josc[k1], 1)[0] for k1 in range(6)])   # m per % along t2
    assert np.all(slopes > 0), slopes
    assert np.all(np.diff(slopes) < 0), slopes                 # steeper for thinner first links
    assert slopes[0] >= 2.0 * slopes[5], slopes                # steeply: t1 = 1 mm vs 6 mm
    for k2 in range(6):
        assert np.all(np.diff(josc[:3, k2]) < 0), (k2, josc[:, k2])     # t1 = 1 -> 2 -> 3 mm lowers J_osc


def test_heavy_links_raise_oscillation_too(default_study):
    """Gearbox elasticity: J_osc is not monotone in mass; the heaviest configuration is dominated."""
    _, rows, _ = default_study
    josc, mass = _grid(rows, "J_osc_m"), _grid(rows, "mass_kg")
    diag = np.array([josc[k, k] for k in range(6)])
    assert 0 < np.argmin(diag) < 5, diag                                  # interior minimum on t1 = t2
    assert diag[5] > diag.min()
    heaviest = int(np.argmax(mass.ravel(order="F"))) + 1
    assert heaviest == 36 and rows[35]["pareto"] == "0"


def test_pareto_set_is_small_with_infinite_and_finite_lives(default_study):
    _, rows, _ = default_study
    cands = [r for r in rows if r["pareto"] == "1"]
    assert 2 <= len(cands) <= 9
    lives = [r["lifetime_h"] for r in cands]
    assert all(v != "" for v in lives)
    assert "inf" in lives and any(v != "inf" for v in lives)
