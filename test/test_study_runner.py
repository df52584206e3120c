"""Runner, store, results, figures and report on a tiny real model (no robot simulation):
two cantilevered hollow square tubes in series, root stress from a cyclic tip load.

The study machinery (pool, Dask, SQLite, resume, error rows, Pareto, choice, outputs) is the
product's; only the per-configuration model is this closed-form one.
"""

import math
import os
import sqlite3
import struct
import zlib

import numpy as np
import pytest

from flexrobot_common.errors import UserError
from flexrobot_fatigue.accumulator import analyse_point
from flexrobot_fatigue.material import get_material
from flexrobot_sim.dynamics.section import HollowSquare
from flexrobot_sim.study.results import FIXED_COLUMNS, Row, choose, read_csv
from flexrobot_sim.study.runner import Progress, run_study
from flexrobot_sim.study.spec import parse_study
from flexrobot_sim.study.store import StudyStore, check_writable

K1, K2 = "links.1.section.t", "links.2.section.t"
L1, L2, A_EDGE, PAYLOAD_KG, JOINTS_KG, C_GEAR = 0.5, 0.5, 0.035, 3.0, 6.0, 2.0e5
S355 = get_material("S355")


def _tip_model(t1, t2):
    s1, s2 = HollowSquare(A_EDGE, t1), HollowSquare(A_EDGE, t2)
    m1, m2 = s1.mass_per_length(S355.density_kg_m3) * L1, s2.mass_per_length(S355.density_kg_m3) * L2
    force = (PAYLOAD_KG + m2 / 2) * 9.81 * 8.0          # dynamic tip load of the swing
    ei1, ei2 = S355.E_pa * s1.I_y_m4, S355.E_pa * s2.I_y_m4
    bend = (force * L1 ** 3 / (3 * ei1) + force * L2 * L1 ** 2 / (2 * ei1)
            + L2 * (force * L1 ** 2 / (2 * ei1) + force * L2 * L1 / ei1) + force * L2 ** 3 / (3 * ei2))
    gear = (m1 + m2) ** 2 * 9.81 * (L1 + L2) ** 2 / C_GEAR * 0.05   # heavier arms excite the gear
    root_moment = force * (L1 + L2)
    sigma_a = 2.5 * root_moment / (s1.I_y_m4 / (A_EDGE / 2))      # K_t = 2.5 at the welded root
    return m1 + m2 + JOINTS_KG, bend + gear, sigma_a


def toy_evaluate(task):
    t1, t2 = task["params"][K1], task["params"][K2]
    if t1 == 0.0025 and t2 == 0.0015:
        raise FloatingPointError("integrator diverged at t = 0.37 s")
    if task["overrides"].get("toy.crash") and t1 == 0.0035 and t2 == 0.0025:
        os._exit(3)                                   # a worker that dies outright
    mass, josc, _ = _tip_model(t1, t2)
    return dict(c=task["c"], params=task["params"], status="ok", mass_kg=mass, J_osc_m=josc, t_task_s=2.0,
                mcap=task["mcap"], point_materials={"link1.root.c1": "S355"}, wall_s=0.0)


def toy_fatigue(task):
    t1, t2 = task["params"][K1], task["params"][K2]
    _, _, sigma_a = _tip_model(t1, t2)
    t = np.linspace(0.0, 2.0, 401)
    sigma = sigma_a * np.sin(2 * np.pi * 2.0 * t)
    res = analyse_point(t, sigma, np.zeros_like(t), S355, name="link1.root.c1")
    return dict(c=task["c"], status="ok", lifetime_s=res.lifetime_s, critical_point=res.name,
                points=[dict(name=res.name, damage=res.damage, lifetime_s=res.lifetime_s)], wall_s=0.0)


def toy_mass(robot_path, overrides):
    return _tip_model(overrides[K1], overrides[K2])[0]


VALUES = [0.0015, 0.0025, 0.0035]


def toy_spec(constraints=(), required_life_h=1.0, fixed=None):
    return parse_study({"study": {"set": fixed or {},
        "name": "toy", "parameters": [{"key": K1, "label": "t1", "unit": "mm", "values": VALUES},
                                      {"key": K2, "label": "t2", "unit": "mm", "values": VALUES}],
        "reference": {K1: 0.0025, K2: 0.0025}, "constraints": list(constraints),
        "fatigue": {"required_life_h": required_life_h}}})


def run_toy(spec, out, **kw):
    return run_study(spec, out, evaluate_fn=toy_evaluate, fatigue_fn=toy_fatigue_by_c, mass_fn=toy_mass,
                     validate=False, progress=Progress(enabled=False), **kw)


def toy_fatigue_by_c(task):
    """The fatigue stage's task names c (and the run); the toy recomputes its stresses from c."""
    from flexrobot_sim.study.spec import configuration_indices

    spec = toy_spec()
    k = configuration_indices(task["c"], tuple(len(a.values) for a in spec.axes))
    return toy_fatigue({**task, "params": {K1: VALUES[k[0]], K2: VALUES[k[1]]}})


# --- the whole pipeline on a local pool --------------------------------------------------------
@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "local"
    spec = toy_spec(constraints=["links.2.section.t <= links.1.section.t + 0.0011"])
    return spec, run_toy(spec, out, workers=2)


def test_rows_statuses_and_criteria(local_run):
    spec, run = local_run
    rows = read_csv(run.csv_path)
    assert [int(r["c"]) for r in rows] == list(range(1, 10))
    assert list(rows[0]) == ["c", K1, K2, *FIXED_COLUMNS]
    by_c = {int(r["c"]): r for r in rows}
    assert by_c[7]["status"] == "skipped" and "constraint" in by_c[7]["note"]    # t1 1.5, t2 3.5 mm
    assert by_c[2]["status"] == "error: FloatingPointError: integrator diverged at t = 0.37 s"
    assert by_c[2]["mass_kg"] == "" and by_c[2]["pareto"] == "0"
    m0 = toy_mass(None, {K1: 0.0025, K2: 0.0025})
    for c, r in by_c.items():
        if r["status"] != "ok":
            continue
        t1, t2 = float(r[K1]), float(r[K2])
        mass, josc, _ = _tip_model(t1, t2)
        assert float(r["mass_kg"]) == mass and float(r["J_osc_m"]) == josc
        assert float(r["J_m_percent"]) == pytest.approx((mass / m0 - 1) * 100, rel=1e-12)
        assert configuration_of(t1, t2) == c


def configuration_of(t1, t2):
    return VALUES.index(t1) + 3 * VALUES.index(t2) + 1


def test_pareto_flags_and_lifetimes(local_run):
    spec, run = local_run
    rows = [r for r in read_csv(run.csv_path) if r["status"] == "ok"]
    F = np.array([[float(r["J_m_percent"]), float(r["J_osc_m"])] for r in rows])
    for i, r in enumerate(rows):
        dominated = any(np.all(F[j] <= F[i]) and np.any(F[j] < F[i]) for j in range(len(F)))
        assert r["pareto"] == ("0" if dominated else "1")
        if r["pareto"] == "1":
            life = toy_fatigue_by_c({"c": int(r["c"])})["lifetime_s"] / 3600
            assert r["lifetime_h"] == ("inf" if math.isinf(life) else repr(life))
        else:
            assert r["lifetime_h"] == ""
    chosen = [r for r in rows if r["chosen"] == "1"]
    assert len(chosen) == 1
    meeting = [r for r in rows if r["pareto"] == "1" and float(r["lifetime_h"]) >= spec.required_life_h]
    assert chosen[0]["c"] == min(meeting, key=lambda r: float(r["mass_kg"]))["c"]


def test_outputs_figures_and_report(local_run):
    spec, run = local_run
    for name, path in run.figures.items():
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        w, h = struct.unpack(">II", data[16:24])
        assert w > 300 and h > 200
        assert zlib.crc32(data) and path.stat().st_size > 5000     # not an empty canvas
    text = run.report_path.read_text()
    for fig in ("configuration_matrix.png", "pareto_front.png", "lifetime.png"):
        assert f"](figures/{fig})" in text
    assert f"**c={run.result.chosen.c} (" in text and "Reason:" in text
    assert "c=7: constraint links.2.section.t <= links.1.section.t + 0.0011" in text


def test_resume_runs_only_missing_and_reproduces(local_run, tmp_path):
    spec, run = local_run
    out = tmp_path / "again"
    first = run_toy(spec, out, workers=1)
    assert first.evaluated_now == 8 and (out / "results.csv").read_text() == run.csv_path.read_text()
    con = sqlite3.connect(out / "study.sqlite")
    with con:
        con.execute("DELETE FROM configs WHERE c IN (1, 5, 7)")
        con.execute("DELETE FROM fatigue WHERE c = (SELECT min(c) FROM fatigue)")
    con.close()
    with pytest.raises(UserError, match="--resume"):
        run_toy(spec, out, workers=1)
    again = run_toy(spec, out, workers=1, resume=True)
    assert again.evaluated_now == 2 and again.fatigue_now >= 1    # 7 is skipped: re-listed, not simulated
    assert (out / "results.csv").read_text() == run.csv_path.read_text()
    nothing = run_toy(spec, out, workers=1, resume=True)
    assert nothing.evaluated_now == 0 and nothing.fatigue_now == 0


def test_resume_refuses_another_study(local_run, tmp_path):
    spec, run = local_run
    out = tmp_path / "s"
    run_toy(toy_spec(), out, workers=1)
    with pytest.raises(UserError, match="different study"):
        run_toy(toy_spec(required_life_h=5.0), out, workers=1, resume=True)


def test_dask_local_cluster_gives_identical_results(local_run, tmp_path):
    from distributed import LocalCluster

    spec, run = local_run
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        d = run_toy(spec, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert d.evaluated_now == 8
    assert d.csv_path.read_text() == run.csv_path.read_text()


def test_dead_worker_is_recorded_and_study_goes_on(tmp_path):
    run = run_toy(toy_spec(fixed={"toy.crash": True}), tmp_path / "crash", workers=2)
    rows = {int(r["c"]): r for r in read_csv(run.csv_path)}
    assert rows[configuration_of(0.0035, 0.0025)]["status"] == \
        "error: RuntimeError: the worker process died while running it"
    assert sum(r["status"] == "ok" for r in rows.values()) == 7   # all but the crash and the divergence


# --- bad input -------------------------------------------------------------------------------
def test_unwritable_directory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(UserError, match="not writable"):
        check_writable(blocker / "study")


def test_scheduler_address_must_name_a_protocol(tmp_path):
    # an unreachable one is tested through the CLI (test_study_cli.py)
    with pytest.raises(UserError, match="expected an address"):
        run_toy(toy_spec(), tmp_path / "y", scheduler="localhost")


# --- store and choice ---------------------------------------------------------------------------
def test_store_round_trip_inf_and_hash(tmp_path):
    store = StudyStore.open(tmp_path, "h1", {"name": "a"}, resume=False)
    store.put_config(dict(c=3, params={K1: 0.001}, status="ok", mass_kg=1.5, J_osc_m=0.25, t_task_s=2.0,
                          mcap="runs/c03.mcap", point_materials={"p": "S355"}))
    store.put_fatigue(dict(c=3, status="ok", lifetime_s=math.inf, critical_point="p", points=[{"x": 1}]))
    store.close()
    again = StudyStore.open(tmp_path, "h1", {"name": "a"}, resume=True)
    assert again.configs()[3]["params"] == {K1: 0.001} and again.configs()[3]["point_materials"] == {"p": "S355"}
    assert again.fatigue()[3]["lifetime_s"] == math.inf
    assert again.con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    again.close()


def _row(c, mass, josc, life):
    return Row(c=c, k=(c,), params={}, status="ok", mass_kg=mass, J_m_percent=mass, J_osc_m=josc, pareto=True,
               lifetime_h=life, fatigue_status="ok")


def test_choice_is_lightest_candidate_meeting_the_life():
    rows = [_row(1, 1.0, 9.0, 10.0), _row(2, 2.0, 5.0, 5000.0), _row(3, 3.0, 1.0, math.inf)]
    pick, why = choose(rows, 1000.0)
    assert pick.c == 2 and "c=1 (10 h)" in why
    pick, why = choose(rows, 1e9)
    assert pick.c == 3 and "infinite" in why
    rows[2].lifetime_h = 20.0
    pick, why = choose(rows, 1e9)
    assert pick is None and "longest-lived is c=2" in why


def test_one_study_process_per_directory(tmp_path):
    first = StudyStore.open(tmp_path, "h", {}, resume=False)
    with pytest.raises(UserError, match="in use by another running study"):
        StudyStore.open(tmp_path, "h", {}, resume=True)
    first.close()
    StudyStore.open(tmp_path, "h", {}, resume=True).close()


def test_progress_bar_on_a_terminal(tmp_path):
    import io

    stream = io.StringIO()
    run_study(toy_spec(), tmp_path / "tty", evaluate_fn=toy_evaluate, fatigue_fn=toy_fatigue_by_c,
              mass_fn=toy_mass, validate=False, progress=Progress(stream=stream, enabled=True), workers=1)
    text = stream.getvalue()
    assert "\x1b[" in text and "9/9" in text and "ETA" in text     # a rich bar, not log lines
    assert "simulate: [" not in text
