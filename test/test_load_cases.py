"""Several load cases with duty shares through the study and `flexrobot simulate` (issue 13, item 3).

Per configuration every case is simulated (runs/cNN/<case>.mcap); J_osc and every criterion is the
maximum over the cases, the lifetime the duty-cycle mix 1/L = max_p sum_i s_i D_i,p / t_i
(flexrobot_fatigue.duty_cycle).  The studies are small: the default robot's pick-and-place with
short dwells, one or two wall thicknesses of the first link thin enough to be damaged.
"""

import copy
import json
import math
import shutil
import sqlite3

import pytest
import yaml

from flexrobot_sim.cli import main
from flexrobot_sim.load_case import LoadCase, case_overrides
from flexrobot_sim.robot import load_robot
from flexrobot_sim.simulate import simulate
from flexrobot_sim.study.results import CASE_COLUMNS, read_csv
from flexrobot_sim.study.runner import Progress, run_study
from flexrobot_sim.study.spec import load_study

K1 = "links.1.section.t"
BASE = load_robot().spec["trajectory"]
A = {**copy.deepcopy(BASE), "dwell": 0.1}                                       # the default move, short dwells
B = {"kind": "time_optimal", "waypoints": [[0.0, 0.2, -0.5], [-0.8, 0.6, -1.3]], # another move, time-optimal
     "v_max": BASE["v_max"], "a_max": BASE["a_max"], "dwell": 0.1}
SHORT = {**copy.deepcopy(BASE), "waypoints": [[0.0, 0.3, -0.6], [0.5, 0.5, -0.9]], "dwell": 0.1}


def write_study(path, *, values, cases=None, **extra):
    body = {"name": path.stem, "parameters": [{"key": K1, "label": "t1", "unit": "mm", "values": values}],
            "reference": {K1: 0.004}, "fatigue": {"required_life_h": 1.0}, **extra}
    if cases is not None:
        body["load_cases"] = cases
    path.write_text(yaml.safe_dump({"study": body}))
    return path


def study(path, out):
    return run_study(load_study(path), out, workers=1, progress=Progress(enabled=False), figures=False)


def rows_of(run):
    return {int(r["c"]): r for r in read_csv(run.csv_path)}


@pytest.fixture(scope="module")
def two_cases(tmp_path_factory):
    """a: the default move 70 %, b: another time-optimal move 30 %; t1 = 1 and 2 mm, and 17.5 mm (a / 2:
    no tube, the configuration fails)."""
    tmp = tmp_path_factory.mktemp("two")
    path = write_study(tmp / "two.yaml", values=[0.001, 0.002, 0.0175], simulate={"warmup_cycles": 1},
                       cases=[{"name": "a", "trajectory": A, "share": 0.7},
                              {"name": "b", "trajectory": B, "share": 0.3}])
    return path, study(path, tmp / "out")


def fatigue_json(capsys, *args):
    code = main(["fatigue", *args, "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    return json.loads(out.out)


@pytest.mark.slow        # the studies of this file take 20-40 s with their workers
def test_each_case_is_recorded_and_stored_planned_once(two_cases):
    _, run = two_cases
    runs = run.out_dir / "runs"
    assert sorted(p.relative_to(runs).as_posix() for p in runs.rglob("*.mcap")) == \
        ["c01/a.mcap", "c01/b.mcap", "c02/a.mcap", "c02/b.mcap"]
    assert not (run.out_dir / "runs" / "c01.mcap").exists()
    # the time-optimal case is planned once for the reference (t1 = 4 mm) and stored; the double-S is not
    assert (run.out_dir / "trajectory_b.csv").is_file()
    assert not (run.out_dir / "trajectory_a.csv").exists() and not (run.out_dir / "trajectory.csv").exists()
    header = read_csv(run.csv_path)[0].keys()
    for case in ("a", "b"):
        assert all(f"{col}@{case}" in header for col in CASE_COLUMNS)
    failed = rows_of(run)[3]["status"]
    assert failed.startswith("error: UserError: load case a: ") and "0.0175" in failed, failed
    report = (run.out_dir / "report.md").read_text()
    assert "load cases (duty cycle): a (double_s, 70 %), b (time_optimal, 30 %)" in report
    assert "### Each load case of the candidates" in report and "`runs/cNN/<case>.mcap`" in report


@pytest.mark.slow
def test_study_lifetime_is_the_fatigue_cli_duty_cycle_of_its_own_runs(two_cases, capsys):
    _, run = two_cases
    row = rows_of(run)[1]
    assert row["pareto"] == "1"
    life_h = float(row["lifetime_h"])
    assert math.isfinite(life_h) and life_h > 0          # t1 = 1 mm is damaged: the mix is not trivial
    runs = run.out_dir / "runs" / "c01"
    mix = fatigue_json(capsys, "--case", f"{runs / 'a.mcap'}:0.7", "--case", f"{runs / 'b.mcap'}:0.3")
    assert mix["lifetime_h"] == pytest.approx(life_h, rel=1e-12)
    assert mix["critical_point"] == row["critical_point"]


@pytest.mark.slow
def test_study_lifetime_is_the_closed_form_of_the_single_case_damages(two_cases, capsys):
    """1/L = max_p (0.7 D_a,p / t_a + 0.3 D_b,p / t_b), D and t of each case from its own analysis."""
    _, run = two_cases
    row = rows_of(run)[1]
    runs = run.out_dir / "runs" / "c01"
    single = {case: {p["name"]: p for p in fatigue_json(capsys, str(runs / f"{case}.mcap"))["points"]}
              for case in ("a", "b")}
    rate = {name: 0.7 * single["a"][name]["damage"] / single["a"][name]["t_task_s"]
            + 0.3 * single["b"][name]["damage"] / single["b"][name]["t_task_s"] for name in single["a"]}
    worst = max(rate, key=rate.get)
    assert float(row["lifetime_h"]) == pytest.approx(1.0 / rate[worst] / 3600.0, rel=1e-9)
    assert row["critical_point"] == worst
    # each case alone: its own lifetime column; the mix of two different critical points outlives both here
    for case in ("a", "b"):
        alone_h = min(p["t_task_s"] / p["damage"] / 3600 for p in single[case].values() if p["damage"] > 0)
        assert float(row[f"lifetime_h@{case}"]) == pytest.approx(alone_h, rel=1e-9)
        assert float(row[f"lifetime_h@{case}"]) < float(row["lifetime_h"])


@pytest.mark.slow
def test_study_j_osc_is_the_worst_case(two_cases):
    path, run = two_cases
    row = rows_of(run)[1]
    spec = load_study(path)
    cycles = 1 + spec.warmup_cycles
    josc = {}
    for case in spec.load_cases:
        over = case_overrides(case)
        if case.name == "b":       # the study's stored reference plan, as every configuration runs it
            over["trajectory"] = {"kind": "file", "path": str(run.out_dir / "trajectory_b.csv"), "cycles": 1}
        result = simulate(load_robot(None, {K1: 0.001, **over}), cycles=cycles)
        josc[case.name] = result.J_osc_m
        assert float(row[f"J_osc_m@{case.name}"]) == pytest.approx(result.J_osc_m, rel=1e-12)
        assert float(row[f"t_settle_s@{case.name}"]) == pytest.approx(result.criteria.t_settle, rel=1e-12)
    assert josc["a"] != josc["b"]
    assert float(row["J_osc_m"]) == max(josc.values())
    for col in CASE_COLUMNS[:-2]:      # every criterion: the maximum over the cases
        assert float(row[col]) == max(float(row[f"{col}@a"]), float(row[f"{col}@b"]))


@pytest.mark.slow
def test_resume_reuses_the_stored_trajectories(two_cases, tmp_path):
    path, ref = two_cases
    out = tmp_path / "resumed"
    shutil.copytree(ref.out_dir, out)                       # the finished study, then c = 2 forgotten
    stored = out / "trajectory_b.csv"
    before = stored.stat()
    with sqlite3.connect(out / "study.sqlite") as db:       # an interruption: c = 2 never finished
        db.execute("DELETE FROM configs WHERE c = 2")
        db.execute("DELETE FROM fatigue WHERE c = 2")
    (out / "runs" / "c02" / "b.mcap").unlink()
    run = run_study(load_study(path), out, workers=1, progress=Progress(enabled=False), figures=False, resume=True)
    assert run.evaluated_now == 1
    after = stored.stat()
    assert (after.st_ino, after.st_mtime_ns) == (before.st_ino, before.st_mtime_ns)   # read, not planned anew
    assert run.csv_path.read_text() == ref.csv_path.read_text()
    assert (out / "runs" / "c02" / "b.mcap").is_file()


@pytest.mark.slow
def test_the_same_case_twice_is_the_single_case(tmp_path):
    """Cases a = b = A with shares 0.5 / 0.5: the single-case lifetime (1e-12) and J_osc."""
    single = study(write_study(tmp_path / "single.yaml", values=[0.001], set={"trajectory.dwell": 0.1}),
                   tmp_path / "single")
    twice = study(write_study(tmp_path / "twice.yaml", values=[0.001],
                              cases=[{"name": "a", "trajectory": A, "share": 0.5},
                                     {"name": "b", "trajectory": A, "share": 0.5}]), tmp_path / "twice")
    assert (single.out_dir / "runs" / "c01.mcap").is_file()          # a single case keeps runs/cNN.mcap
    assert (twice.out_dir / "runs" / "c01" / "b.mcap").is_file()
    s, t = rows_of(single)[1], rows_of(twice)[1]
    assert math.isfinite(float(s["lifetime_h"]))
    assert float(t["lifetime_h"]) == pytest.approx(float(s["lifetime_h"]), rel=1e-12)
    assert t["critical_point"] == s["critical_point"]
    assert float(t["J_osc_m"]) == float(s["J_osc_m"]) == float(t["J_osc_m@a"]) == float(t["J_osc_m@b"])
    assert "J_osc_m@a" not in s


# --- flexrobot simulate with a robot file of load_cases ------------------------------------------------
def robot_with_cases(tmp_path, cases, **extra):
    spec = copy.deepcopy(load_robot().spec)
    spec.pop("trajectory")
    spec["load_cases"] = cases
    spec.update(extra)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def simulate_json(capsys, *args):
    code = main(["simulate", *args, "--json", "--cycles", "1", "--rate", "500"])
    out = capsys.readouterr()
    assert code == 0, out.err
    return json.loads(out.out)


def test_simulate_runs_the_first_case_or_the_named_one(tmp_path, capsys):
    other = {**SHORT, "waypoints": [[0.0, 0.3, -0.6], [-1.0, 0.6, -1.0]]}
    robot = robot_with_cases(tmp_path, [{"name": "pick", "trajectory": SHORT, "share": 0.6},
                                        {"name": "other", "trajectory": other, "share": 0.4}])
    first = simulate_json(capsys, "--robot", str(robot))
    named = simulate_json(capsys, "--robot", str(robot), "--case", "other")
    assert (first["load_case"], named["load_case"]) == ("pick", "other")
    plan = {c.name: load_robot(None, case_overrides(c)).trajectory(cycles=1).t_task_s
            for c in (LoadCase("pick", 0.6, SHORT), LoadCase("other", 0.4, other))}
    assert first["t_task_s"] == pytest.approx(plan["pick"], abs=2e-3)
    assert named["t_task_s"] == pytest.approx(plan["other"], abs=2e-3)
    assert plan["pick"] != pytest.approx(plan["other"], abs=1e-2)


def test_a_study_takes_the_robot_files_load_cases(tmp_path, capsys):
    robot = robot_with_cases(tmp_path, [case("pick", 0.25), case("log", 0.75, {"kind": "file", "path": "log.csv"})])
    path = write_study(tmp_path / "s.yaml", values=[0.001, 0.002], robot=str(robot))
    spec = load_study(path)
    assert [(c.name, c.share) for c in spec.load_cases] == [("pick", 0.25), ("log", 0.75)] and spec.multi_case
    assert spec.load_cases[1].trajectory["path"] == str(tmp_path / "log.csv")    # relative to the robot file
    # varying a load-case key would give each configuration another task: refused
    path = tmp_path / "vary.yaml"
    path.write_text(yaml.safe_dump({"study": {"robot": str(robot), "parameters": [
        {"key": "load_cases.1.trajectory.dwell", "values": [0.2, 0.3]}]}}))
    code = main(["study", str(path), "-o", str(tmp_path / "out")])
    assert_one_line_error(code, capsys.readouterr().err, "study parameter 'load_cases.1.trajectory.dwell'", "cannot vary")


# --- bad input: one line, exit 2 --------------------------------------------------------------------
def assert_one_line_error(code, err, *fragments):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexrobot: error: "), err
    for f in fragments:
        assert f in lines[0], lines[0]


def case(name, share, trajectory=None):
    return {"name": name, "trajectory": SHORT if trajectory is None else trajectory, "share": share}


BAD_CASES = [
    ([case("a", 0.0), case("b", 1.0)], "share = 0.0 must be a number in (0, 1]"),
    ([case("a", -0.3), case("b", 1.3)], "share = -0.3"),
    ([case("a", 0.7), case("b", 0.2)], "the shares sum to 0.9, not 1"),
    ([case("a", 0.5), case("a", 0.5)], "load case 'a' appears twice"),
    ([case("../x", 0.5), case("b", 0.5)], "'../x' is not a safe case name"),
    ([case("a b", 0.5), case("b", 0.5)], "'a b' is not a safe case name"),
    ([case("a", 1.0, {**SHORT, "kind": "spline"})], "load_cases.1 (a).trajectory.kind = 'spline'"),
    ([{"name": "a", "share": 1.0}], "missing 'trajectory'"),
    ([], "non-empty list"),
]


@pytest.mark.parametrize("cases, fragment", BAD_CASES)
def test_bad_load_cases_in_the_robot_file(tmp_path, capsys, cases, fragment):
    robot = robot_with_cases(tmp_path, cases)
    out = tmp_path / "run.mcap"
    code = main(["simulate", "--robot", str(robot), "-o", str(out)])
    assert_one_line_error(code, capsys.readouterr().err, fragment)
    assert not out.exists()


@pytest.mark.parametrize("cases, fragment", BAD_CASES[:5])
def test_bad_load_cases_in_the_study_file(tmp_path, capsys, cases, fragment):
    path = write_study(tmp_path / "bad.yaml", values=[0.001], cases=cases)
    code = main(["study", str(path), "-o", str(tmp_path / "out")])
    assert_one_line_error(code, capsys.readouterr().err, "study.load_cases", fragment)
    assert not (tmp_path / "out").exists()


def test_trajectory_and_load_cases_together_are_refused(tmp_path, capsys):
    robot = robot_with_cases(tmp_path, [case("a", 1.0)], trajectory=SHORT)
    code = main(["simulate", "--robot", str(robot)])
    assert_one_line_error(code, capsys.readouterr().err, "either trajectory:", "or load_cases:", "not both")
    # a study of load cases cannot set a trajectory key as well
    path = write_study(tmp_path / "both.yaml", values=[0.001], cases=[case("a", 0.5), case("b", 0.5)],
                       set={"trajectory.dwell": 0.2})
    code = main(["study", str(path), "-o", str(tmp_path / "out")])
    assert_one_line_error(code, capsys.readouterr().err, "'trajectory.dwell' cannot be set too")
    assert not (tmp_path / "out").exists()


def test_unknown_case_on_the_command_line(tmp_path, capsys):
    robot = robot_with_cases(tmp_path, [case("pick", 0.5), case("place", 0.5)])
    code = main(["simulate", "--robot", str(robot), "--case", "palletise"])
    assert_one_line_error(code, capsys.readouterr().err, "'palletise': no such load case", "pick, place")
    code = main(["simulate", "--case", "pick"])            # the shipped robot has one trajectory
    assert_one_line_error(code, capsys.readouterr().err, "has no load_cases")


@pytest.mark.slow
def test_the_study_review_finds_the_runs_of_every_configuration(two_cases):
    from flexrobot_sim.review.study_view import read_study

    _, run = two_cases
    st = read_study(run.out_dir)
    # one run per simulated configuration: its first load case by name (runs/cNN/a.mcap)
    assert {c: p.relative_to(run.out_dir).as_posix() for c, p in st.runs.items()} == \
        {1: "runs/c01/a.mcap", 2: "runs/c02/a.mcap"}
