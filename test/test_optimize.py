"""`flexrobot optimize` (issue 14): the search machinery (optuna NSGA-II ask/tell, the study's
pool, store, fatigue stage, Pareto set and chosen-design rule) on a closed-form bi-objective
toy with a known Pareto front, durability under kill -9, and bad input through the CLI.

The toy (ZDT1 of Zitzler, Deb & Thiele 2000, two variables): mass = m_0 (1 + x1), so
J_m = 100 x1 %, and J_osc = g (1 - sqrt(x1 / g)) with g = 1 + x2 (a milder g than ZDT1's 1 + 9 x2); its Pareto front is x2 = 0,
J_osc = 1 - sqrt(J_m / 100). Lifetime L = 1e4 (0.1 + x1) h, so a required life R excludes
x1 < R / 1e4 - 0.1.
"""

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import committed_configs

from flexrobot_common.errors import UserError
from flexrobot_sim.cli import main
from flexrobot_sim.criteria import CRITERIA
from flexrobot_sim.optimize.hypervolume import compare_fronts, hypervolume, normalised_hypervolume
from flexrobot_sim.optimize.search import OptimizeProgress, run_optimize
from flexrobot_sim.optimize.space import parse_optimize
from flexrobot_sim.study.pareto import pareto_mask
from flexrobot_sim.study.results import read_csv

X1, X2 = "toy.x1", "toy.x2"
HERE = Path(__file__).resolve().parent


# --- the toy ---------------------------------------------------------------------------------------
def zdt1(x1: float, x2: float) -> tuple[float, float]:
    g = 1.0 + x2
    return 1.0 + x1, g * (1.0 - math.sqrt(x1 / g))


def toy_evaluate(task):
    x1, x2 = task["params"][X1], task["params"][X2]
    if task["overrides"].get("toy.sleep_s"):
        time.sleep(task["overrides"]["toy.sleep_s"])      # a window for the kill test
    mass, josc = zdt1(x1, x2)
    return dict(c=task["c"], params=task["params"], status="ok", mass_kg=mass, J_osc_m=josc, t_task_s=2.0,
                mcap=task["mcap"], point_materials={"link1.root.c1": "S355"}, wall_s=0.0)


def toy_fatigue(task):
    life_h = 1e4 * (0.1 + task["params"][X1])
    return dict(c=task["c"], status="ok", lifetime_s=life_h * 3600.0, critical_point="link1.root.c1",
                points=[dict(name="link1.root.c1", lifetime_s=life_h * 3600.0, utilisation=1.5)], wall_s=0.0)


def toy_mass(robot_path, overrides):
    return 1.0


def toy_spec(required_life_h=1.0, trials=200, population=20, constraints=(), fixed=None, objectives=None,
             sampler="nsga2", search_life_h=None):
    """The toy's study; the sampler explicit (the tests' bounds were measured per sampler; None:
    the default); search_life_h: optimize.required_life_h (None: the study's required_life_h)."""
    o = {"trials": trials, "seed": 3, "population": population,
         "parameters": [{"key": X1, "low": 0.0, "high": 1.0}, {"key": X2, "low": 0.0, "high": 1.0}]}
    if sampler is not None:
        o["sampler"] = sampler
    if objectives:
        o["objectives"] = objectives
    if search_life_h is not None:
        o["required_life_h"] = search_life_h
    return parse_optimize({"study": {"name": "zdt1", "set": fixed or {}, "parameters": [],
                                     "reference": {X1: 0.0, X2: 0.0}, "constraints": list(constraints),
                                     "fatigue": {"required_life_h": required_life_h}, "optimize": o}})


def run_toy(spec, out, **kw):
    kw.setdefault("workers", 1)
    return run_optimize(spec, out, evaluate_fn=toy_evaluate, fatigue_fn=toy_fatigue, mass_fn=toy_mass,
                        validate=False, progress=OptimizeProgress(enabled=False, stream=open(os.devnull, "w")),
                        **kw)


def front_distance(rows) -> tuple[float, float]:
    """(largest distance of a reported Pareto point to the true front, largest distance of a
    true-front point to the reported set), in (J_m / 100, J_osc)."""
    P = np.array([[float(r["J_m_percent"]) / 100, float(r["J_osc_m"])] for r in rows if r["pareto"] == "1"])
    f1 = np.linspace(0.0, 1.0, 2001)
    true = np.column_stack([f1, 1.0 - np.sqrt(f1)])
    d = np.linalg.norm(P[:, None, :] - true[None, :, :], axis=2)
    return float(d.min(axis=1).max()), float(d.min(axis=0).max())


# --- hypervolume against closed forms -----------------------------------------------------------------
def test_hypervolume_closed_forms():
    assert hypervolume([[0.0, 0.0]], [1.0, 2.0]) == 2.0
    assert hypervolume([[0.5, 0.0], [0.0, 0.5], [0.6, 0.6]], [1.0, 1.0]) == pytest.approx(0.75)
    assert hypervolume([[2.0, 0.0]], [1.0, 1.0]) == 0.0                     # beyond the reference
    # 3-D: two boxes 0.5 x 1 x 1 and 1 x 0.5 x 0.5 overlapping in 0.5 x 0.5 x 0.5
    assert hypervolume([[0.5, 0, 0], [0, 0.5, 0.5]], [1, 1, 1]) == pytest.approx(0.625)
    # the staircase under the linear front f2 = 1 - f1 (n points) tends to the triangle + margins
    f1 = np.linspace(0, 1, 2001)
    assert hypervolume(np.column_stack([f1, 1 - f1]), [1.1, 1.1]) == pytest.approx(1.21 - 0.5, abs=1e-3)
    # normalisation: the same points scaled by 1000 in one objective give the same value
    F = np.array([[0.0, 1.0], [0.5, 0.25], [1.0, 0.0]])
    assert normalised_hypervolume([F])[0] == pytest.approx(normalised_hypervolume([F * [1000, 1]])[0])
    cmp = compare_fronts(np.array([[0.4, 0.4]]), np.array([[0.0, 1.0], [1.0, 0.0], [0.5, 0.5]]))
    # ideal (0, 0), nadir (1, 1), reference 1.1: 0.7^2 against the staircase 0.05 + 0.3 + 0.11
    assert cmp["hv_search"] == pytest.approx(0.49) and cmp["hv_grid"] == pytest.approx(0.46)
    assert len(cmp["undominated"]) == 1


# --- the search on the toy -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def toy_run(tmp_path_factory):
    return run_toy(toy_spec(trials=100, population=16), tmp_path_factory.mktemp("opt") / "zdt1")


@pytest.fixture(scope="module")
def tpe_toy_run(tmp_path_factory):
    return run_toy(toy_spec(trials=100, population=16, sampler="tpe"), tmp_path_factory.mktemp("opt") / "zdt1_tpe")


def _check_front(run, near_max: float, cover_max: float, hv_min: float) -> None:
    rows = read_csv(run.csv_path)
    assert sum(r["status"] == "ok" for r in rows) == 100
    near, cover = front_distance(rows)
    assert near < near_max and cover < cover_max, (near, cover)
    P = np.array([[float(r["J_m_percent"]) / 100, float(r["J_osc_m"])] for r in rows if r["pareto"] == "1"])
    f1 = np.linspace(0.0, 1.0, 4001)
    true = hypervolume(np.column_stack([f1, 1.0 - np.sqrt(f1)]), [1.1, 1.1])
    assert hypervolume(P, [1.1, 1.1]) / true > hv_min
    assert run.result.chosen is not None and run.result.chosen.pareto


def test_front_within_distance_of_the_known_front(toy_run):
    # NSGA-II (sampler: nsga2), 100 trials, seed 3, population 16, one worker: the bounds were
    # measured for it (0.084, 0.168, 87 %; 0.096, 0.151, 91 % since the first generation starts
    # at the corners, 2026-12-18); random sampling of the same budget (seed 3) gives 0.30, 0.19, 82 %
    _check_front(toy_run, 0.1, 0.2, 0.85)


def test_tpe_front_within_distance_of_the_known_front(tpe_toy_run):
    # TPE (the default sampler), the same toy, budget and seed, 16 random start-up trials
    # (measured 2026-12-18: 0.025, 0.054, 96.9 %); bounds with the same kind of margin as NSGA-II's
    _check_front(tpe_toy_run, 0.05, 0.1, 0.95)


def test_trials_csv_columns_and_every_lifetime(toy_run):
    rows = read_csv(toy_run.csv_path)
    assert list(rows[0])[:3] == ["number", X1, X2]
    for c in ("mass_kg", "J_m_percent", "J_osc_m", "lifetime_h", "feasible", "pareto", "status"):
        assert c in rows[0]
    for r in rows:        # every trial's lifetime, not only the candidates'
        assert float(r["lifetime_h"]) == pytest.approx(1e4 * (0.1 + float(r[X1])), rel=1e-12)
        assert float(r["J_m_percent"]) == pytest.approx(100 * float(r[X1]), rel=1e-9, abs=1e-12)
    assert [int(r["number"]) for r in rows] == list(range(1, len(rows) + 1))
    text = toy_run.report_path.read_text()
    for fig in ("pareto_front.png", "hypervolume.png", "parallel_coordinates.png"):
        assert f"](figures/{fig})" in text and (toy_run.out_dir / "figures" / fig).stat().st_size > 5000


def test_the_first_generation_starts_at_the_corners(toy_run):
    from flexrobot_sim.optimize.search import initial_corners

    rows = read_csv(toy_run.csv_path)
    first = {(float(r[X1]), float(r[X2])) for r in rows[:4]}
    assert first == {(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)}     # 4 corners fit a population of 16
    assert len({(float(r[X1]), float(r[X2])) for r in rows[4:16]} & first) == 0
    # more corners than a population: the two ends of the diagonal only
    assert initial_corners(toy_spec(population=3)) == [{X1: 0.0, X2: 0.0}, {X1: 1.0, X2: 1.0}]


def test_life_constraint_never_pareto_nor_chosen(tmp_path):
    required = 3000.0          # infeasible below x1 = 0.2
    run = run_toy(toy_spec(required_life_h=required, trials=40, population=10), tmp_path / "life")
    rows = read_csv(run.csv_path)
    short = [r for r in rows if float(r["lifetime_h"]) < required]
    assert short, "the toy must produce trials below the required life"
    assert all(r["feasible"] == "0" and r["pareto"] == "0" and r["chosen"] == "0" for r in short)
    chosen = [r for r in rows if r["chosen"] == "1"]
    assert len(chosen) == 1 and float(chosen[0]["lifetime_h"]) >= required
    pareto = [r for r in rows if r["pareto"] == "1"]
    assert chosen[0]["number"] == min(pareto, key=lambda r: float(r["mass_kg"]))["number"]
    # the unconstrained front would reach x1 = 0 (J_m = 0): the constrained one stops at x1 = 0.2
    assert min(float(r["J_m_percent"]) for r in pareto) >= 20.0 - 1e-9


def test_no_life_requirement_keeps_every_simulated_design(tmp_path):
    from flexrobot_sim.optimize.search import life_constraint

    # optimize.required_life_h 0: the study's 3000 h no longer constrains the search
    run = run_toy(toy_spec(required_life_h=3000.0, trials=30, population=10, search_life_h=0), tmp_path / "free")
    rows = read_csv(run.csv_path)
    assert all(r["feasible"] == "1" for r in rows) and all(r["lifetime_h"] != "" for r in rows)
    assert any(float(r["lifetime_h"]) < 3000.0 for r in rows)
    pareto = [r for r in rows if r["pareto"] == "1"]
    # the corner x1 = 0 (J_m = 0), which the 3000 h requirement excludes, is on the front and chosen
    assert min(float(r["J_m_percent"]) for r in pareto) == 0.0
    assert [r["number"] for r in rows if r["chosen"] == "1"] == [min(pareto, key=lambda r: float(r["mass_kg"]))["number"]]
    assert life_constraint(0.5, 0.0) == 0.0 and life_constraint(None, 0.0) == 1.0
    assert life_constraint(0.5, 1.0) == 0.5 and life_constraint(math.inf, 1.0) == -1e6
    assert "required life: none" in run.report_path.read_text()
    with pytest.raises(UserError, match="required_life_h must be positive"):
        toy_spec(search_life_h=-1.0)


def test_constraint_expressions_prune_before_simulating(tmp_path):
    spec = toy_spec(trials=20, population=6, constraints=["toy.x1 >= 0.5"])
    run = run_toy(spec, tmp_path / "prune")
    rows = read_csv(run.csv_path)
    skipped = [r for r in rows if r["status"] == "skipped"]
    assert skipped and all(float(r[X1]) < 0.5 and r["mcap"] == "" for r in skipped)
    assert all(float(r[X1]) >= 0.5 for r in rows if r["status"] == "ok")
    assert sum(r["status"] == "ok" for r in rows) == 20         # pruned points are not trials of the budget
    with pytest.raises(UserError, match="exclude every one of"):
        run_toy(toy_spec(constraints=["toy.x1 > 2"]), tmp_path / "none")
    assert not (tmp_path / "none").exists()


@pytest.mark.parametrize("sampler", ["tpe", "nsga2"])
def test_same_seed_same_trials_and_resume_refuses_another_seed(tmp_path, sampler):
    # 10 trials with 4 start-up / a population of 4: both samplers past their random start
    a = run_toy(toy_spec(trials=10, population=4, sampler=sampler), tmp_path / "a")
    b = run_toy(toy_spec(trials=10, population=4, sampler=sampler), tmp_path / "b")
    assert a.csv_path.read_text().replace("/a/", "/") == b.csv_path.read_text().replace("/b/", "/")
    with pytest.raises(UserError, match="different study"):
        run_toy(toy_spec(trials=10, population=4, sampler=sampler), tmp_path / "a", resume=True, seed=4)
    more = run_toy(toy_spec(trials=13, population=4, sampler=sampler), tmp_path / "a", resume=True)
    assert more.evaluated_now == 3 and len(more.result.simulated) == 13


def test_default_sampler_is_tpe_and_resume_refuses_another_sampler(tmp_path):
    spec = toy_spec(trials=6, population=4, sampler=None)
    assert spec.sampler == "tpe"
    run_toy(toy_spec(trials=6, population=4, sampler="nsga2"), tmp_path / "n")
    with pytest.raises(UserError, match="different study"):
        run_toy(spec, tmp_path / "n", resume=True)


def test_lifetime_as_third_objective(tmp_path):
    run = run_toy(toy_spec(trials=20, population=8, objectives=["J_m", "J_osc", "lifetime"]), tmp_path / "three")
    ok = [r for r in read_csv(run.csv_path) if r["status"] == "ok"]
    F3 = np.array([[float(r["J_m_percent"]), float(r["J_osc_m"]), -float(r["lifetime_h"])] for r in ok])
    dominated = lambda F, i: bool(np.any(np.all(F <= F[i], axis=1) & np.any(F < F[i], axis=1)))  # noqa: E731
    for i, r in enumerate(ok):
        assert r["pareto"] == ("0" if dominated(F3, i) else "1")
    # the longer life of a heavier design keeps it although (J_m, J_osc) alone dominate it
    assert any(r["pareto"] == "1" and dominated(F3[:, :2], i) for i, r in enumerate(ok))


# --- durability: kill -9 of the process group, then --resume ------------------------------------------
_CHILD = textwrap.dedent("""
    import sys
    sys.path.insert(0, {here!r})
    import test_optimize as t
    from flexrobot_sim.study import runner
    runner._PRELOAD[:] = ["test_optimize"]    # the toy needs no simulation kernels in its workers
    spec = t.toy_spec(trials={trials}, population=6, fixed={{"toy.sleep_s": 0.05}}, sampler={sampler!r})
    t.run_toy(spec, {out!r}, resume={resume}, workers=1)
""")


def _child(out: Path, resume: bool, trials: int, sampler: str) -> subprocess.Popen:
    code = _CHILD.format(here=str(HERE), out=str(out), resume=resume, trials=trials, sampler=sampler)
    return subprocess.Popen([sys.executable, "-c", code], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)




@pytest.mark.parametrize("sampler", ["tpe", "nsga2"])
def test_resume_after_kill9_gives_the_same_trials(tmp_path, sampler):
    trials = 16
    ref = run_toy(toy_spec(trials=trials, population=6, fixed={"toy.sleep_s": 0.05}, sampler=sampler),
                  tmp_path / "ref")
    out = tmp_path / "killed"
    for at in (4, 10):                  # two kills at different points of the search
        proc = _child(out, resume=out.exists(), trials=trials, sampler=sampler)
        deadline = time.monotonic() + 120
        while committed_configs(out) < at and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert proc.poll() is None, proc.stderr.read().decode()
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        assert not (out / "trials.csv").exists()
    proc = _child(out, resume=True, trials=trials, sampler=sampler)
    assert proc.wait(timeout=300) == 0, proc.stderr.read().decode()
    strip = lambda p: p.read_text().replace(str(p.parent), "")  # noqa: E731
    assert strip(out / "trials.csv") == strip(ref.csv_path)


# --- bad input through the CLI --------------------------------------------------------------------------
GOOD = """\
study:
  name: cli
  parameters: []
  reference: {links.1.section.t: 0.004, links.2.section.t: 0.004}
  constraints: CONSTRAINTS
  optimize:
    trials: 2
    parameters:
      - {key: links.1.section.t, low: 0.001, high: 0.006, step: 0.0005, unit: mm}
      - PARAM
"""


def _cli(tmp_path, capsys, param="{key: links.1.material, choices: [EN AW-6082 T6, S355]}", constraints="[]",
         extra=()):
    f = tmp_path / "opt.yaml"
    f.write_text(GOOD.replace("PARAM", param).replace("CONSTRAINTS", constraints))
    out = tmp_path / "out"
    rc = main(["optimize", str(f), "-o", str(out), *extra])
    err = capsys.readouterr().err
    return rc, err, out


@pytest.mark.parametrize("param, extra, message", [
    ("{key: links.2.section.t, low: 0.004, high: 0.004}", (), "low (0.004) must be below high (0.004)"),
    ("{key: links.1.material, choices: [S355, Unobtainium]}", (), "unknown material 'Unobtainium'"),
    ("{key: links.2.section.t, low: 0.001, high: 0.006, lowest: 1}", (), "unknown key 'lowest'"),
    ("{key: links.2.section.foo, low: 0.001, high: 0.006}", (), "links.2.section.foo is not a key"),
    ("{key: links.2.section.t, low: 0.001, high: 0.006, step: 0.0007}", (), "not a whole number of steps"),
    ("{key: links.1.material, choices: [S355]}", ("--trials", "0"), "--trials must be at least 1"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, param, extra, message):
    rc, err, out = _cli(tmp_path, capsys, param=param, extra=extra)
    assert rc == 2 and err.count("\n") == 1 and err.startswith("flexrobot: error: ") and message in err, err
    assert not out.exists()


def test_unknown_sampler_is_one_line_exit_2(tmp_path, capsys):
    f = tmp_path / "opt.yaml"
    f.write_text(GOOD.replace("PARAM", "{key: links.1.material, choices: [S355]}").replace("CONSTRAINTS", "[]")
                 .replace("    trials: 2\n", "    trials: 2\n    sampler: cmaes\n"))
    rc = main(["optimize", str(f), "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "study.optimize.sampler = 'cmaes' is not one of nsga2, tpe" in err, err
    assert not (tmp_path / "out").exists()


def test_tpe_sampler_searches_the_same_space(tmp_path):
    import dataclasses

    spec = toy_spec(trials=24, population=8)
    run = run_toy(dataclasses.replace(spec, sampler="tpe"), tmp_path / "tpe")
    rows = read_csv(run.csv_path)
    assert len(rows) == 24 and all(r["status"] == "ok" for r in rows)
    points = {(float(r[X1]), float(r[X2])) for r in rows}
    assert {(0.0, 0.0), (1.0, 1.0)} <= points and len(points) == 24     # corners first, then no repeats
    # after its 8 random start-up trials TPE concentrates on the front (x2 = 0 of ZDT1)
    assert np.median([float(r[X2]) for r in rows[8:]]) < np.median([float(r[X2]) for r in rows[4:8]])


def test_all_excluding_constraint_is_exit_2_before_simulating(tmp_path, capsys):
    rc, err, out = _cli(tmp_path, capsys, constraints='["links.1.section.t > 0.01"]')
    assert rc == 2 and err.count("\n") == 1 and "exclude every one of" in err, err
    assert not out.exists()              # nothing simulated, nothing written


def test_review_shows_an_optimisation_directory(toy_run, tmp_path, capsys):
    from flexrobot_sim.review.study_view import read_study

    st = read_study(toy_run.out_dir)
    assert not st.grid and len(st.rows) == 100 and {r.c for r in st.candidates} == \
        {r.c for r in toy_run.result.candidates}
    out = tmp_path / "opt.rrd"
    assert main(["review", str(toy_run.out_dir), "-o", str(out)]) == 0, capsys.readouterr().err
    assert out.stat().st_size > 1000


def test_dask_cluster_and_progress_bar_with_hypervolume(tmp_path):
    import io

    from distributed import LocalCluster

    spec = toy_spec(trials=8, population=4)
    local = run_toy(spec, tmp_path / "local", workers=2)
    stream = io.StringIO()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        d = run_optimize(spec, tmp_path / "dask", scheduler=cluster.scheduler_address, evaluate_fn=toy_evaluate,
                         fatigue_fn=toy_fatigue, mass_fn=toy_mass, validate=False, figures=False,
                         progress=OptimizeProgress(stream=stream, enabled=True))
    assert d.evaluated_now == 8
    assert d.csv_path.read_text() == local.csv_path.read_text()     # 2 points per batch, told in order
    text = stream.getvalue()
    assert "\x1b[" in text and "8/8" in text and "ETA" in text and "hypervolume" in text


def _toy_with_residual(task):
    row = toy_evaluate(task)
    # a criterion the study stores with each run: the optimiser must read it back from the store
    row["criteria"] = {CRITERIA["J_residual"].column: (1.0 - task["params"][X1]) ** 2 + task["params"][X2]}
    return row


def test_objective_from_a_stored_run_criterion(tmp_path):
    spec = toy_spec(trials=16, population=8, objectives=["J_m", "J_residual"])
    run = run_optimize(spec, tmp_path / "res", evaluate_fn=_toy_with_residual, fatigue_fn=toy_fatigue,
                       mass_fn=toy_mass, validate=False, workers=1,
                       progress=OptimizeProgress(enabled=False, stream=open(os.devnull, "w")))
    rows = [r for r in read_csv(run.csv_path) if r["status"] == "ok"]
    col = CRITERIA["J_residual"].column
    assert len(rows) == 16 and all(r[col] != "" for r in rows)
    F = np.array([[float(r["J_m_percent"]), float(r[col])] for r in rows])
    assert [r["pareto"] == "1" for r in rows] == list(pareto_mask(F))
