"""`flexrobot review` and live streaming: every recording is read back from its .rrd and checked.

Inputs: a run MCAP written with the project's writer (mcap_writer.Ros2McapWriter + cdr) from analytic
signals, a real simulated run (simulate + write_run_mcap), and a study directory written with the
study's own results/store code. Checks: entity paths and row counts, values round-tripped from the
MCAP, the fatigue panel against the closed-form damage of a fully reversed stress, the 3D link
deflection against the unit-tip shape functions, the CLI's error contract, live streaming into a
headless `rerun --save` server.
"""

import math
import subprocess

import numpy as np
import pytest
from rerun_helpers import _received, read_rrd

from flexrobot_common import cdr, topics
from flexrobot_common.mcap_writer import Ros2McapWriter
from flexrobot_fatigue.material import get_material
from flexrobot_sim.review.blueprint import RUN_APP, STUDY_APP
from flexrobot_sim.review.reader import read_run
from flexrobot_sim.review.review import ReviewOptions, review
from flexrobot_sim.review.shape3d import frame_indices
from flexrobot_sim.review.sinks import rerun_executable

T_S, RATE_HZ, F_HZ, SA_PA = 2.0, 1000.0, 2.0, 300e6       # 4 full stress cycles of 300 MPa


# --- inputs -------------------------------------------------------------------------------------
def write_analytic_run(path, *, T=T_S, sa=SA_PA, qe_amp=1e-4, chunk_size=1 << 20, pad=b""):
    """A run MCAP in the topic contract from closed-form signals, for the default robot."""
    from flexrobot_sim.dynamics.model import build_model
    from flexrobot_sim.robot import load_robot

    robot = load_robot()
    model = build_model(robot)
    n = int(round(T * RATE_HZ)) + 1
    t_ns = np.round(np.arange(n) * 1e9 / RATE_HZ).astype(np.int64)
    t = t_ns * 1e-9
    qd = np.column_stack([0.5 * np.sin(np.pi * t / T), 0.3 + 0.2 * np.sin(2 * np.pi * t / T), -0.6 + 0.1 * t])
    qa = qd - 0.01 * np.sin(2 * np.pi * 3 * t)[:, None]
    qm = qa + 0.002
    ne = len(model.elastic_names)
    qe = qe_amp * np.sin(2 * np.pi * 3 * t[:, None] + np.arange(ne)) / (1 + np.arange(ne))
    des = np.column_stack([0.6 + 0.1 * np.sin(np.pi * t / T), 0.1 * np.cos(np.pi * t / T), 0.4 + 0 * t])
    act = des - 1e-3 * np.sin(2 * np.pi * 5 * t)[:, None] * [1.0, 0.5, 0.2]
    err = des - act
    ee = np.column_stack([des, act, err, np.linalg.norm(err, axis=1)])
    points = ["link1.root.c1", "link1.root.c2", "link2.root.c1"]
    amps = [sa, 0.5 * sa, 0.3 * sa]
    stress = np.column_stack([v for a in amps for v in (a * np.sin(2 * np.pi * F_HZ * t), 0 * t)])
    streams = {
        topics.LINK_JOINTS: (robot.joint_names, dict(positions=qa, velocities=0 * qa, effort=10 * (qm - qa))),
        topics.MOTOR_JOINTS: (robot.joint_names, dict(positions=qm, velocities=0 * qm, effort=12 * (qm - qa))),
        topics.DESIRED_JOINTS: (robot.joint_names, dict(positions=qd, velocities=0 * qd, accelerations=0 * qd)),
        topics.ELASTIC: (model.elastic_names, dict(positions=qe, velocities=0 * qe)),
        topics.END_EFFECTOR: (list(topics.EE_CHANNELS), dict(positions=ee)),
        topics.STRESS: (topics.stress_channels(points), dict(positions=stress)),
    }
    with Ros2McapWriter(path, chunk_size=chunk_size) as bag:
        for topic in streams:
            bag.add_topic(topic, "trajectory_msgs/msg/JointTrajectory")
        bag.add_topic(topics.TASK_CYCLE, "std_msgs/msg/Header")
        for i0 in range(0, n, 50):
            sl = slice(i0, min(n, i0 + 50))
            for topic, (names, fields) in streams.items():
                data = cdr.encode_trajectory(int(t_ns[i0]), names, t_ns[sl] - t_ns[i0],
                                             **{k: v[sl] for k, v in fields.items()})
                bag.write(topic, data + pad, int(t_ns[i0]))
        bag.write(topics.TASK_CYCLE, cdr.encode_header(int(t_ns[-1]), "0"), int(t_ns[-1]))
        bag.add_metadata(topics.META_RUN, {"robot_yaml": robot.to_yaml(), "t_task_s": repr(T),
                                           "mass_kg": repr(robot.mass_kg), "J_osc_m": repr(float(err.max()))})
        bag.add_metadata(topics.META_POINTS, {p: "S355" for p in points})
    return dict(n=n, t=t, qa=qa, qe=qe, ee=ee, stress=stress, points=points, joints=robot.joint_names,
                elastic=model.elastic_names, model=model)


@pytest.fixture(scope="module")
def analytic(tmp_path_factory):
    d = tmp_path_factory.mktemp("review_run")
    info = write_analytic_run(d / "run.mcap")
    info["mcap"] = d / "run.mcap"
    return info


@pytest.fixture(scope="module")
def analytic_rrd(analytic):
    out = analytic["mcap"].with_suffix(".rrd")
    result = review(analytic["mcap"], out)
    return out, result


def column(temporal, entity, component):
    """All rows of one component of a temporal entity, in logging order."""
    return [v for cols in temporal[entity] for v in cols[component]]


# --- run ----------------------------------------------------------------------------------------
def test_run_recording_has_every_panel_with_one_row_per_sample(analytic, analytic_rrd):
    out, result = analytic_rrd
    recs = read_rrd(out)
    assert list(recs) == ["run"]
    app, rows, static, _ = recs["run"]
    assert app == RUN_APP
    n = analytic["n"]
    expected = [f"/series/joints/{j}" for j in analytic["joints"]] + [
        f"/series/torque_nm/{j}" for j in analytic["joints"]] + [
        "/series/ee_error_mm", "/series/elastic_bending/link1", "/series/elastic_bending/link2",
        "/series/elastic_torsion/link1", "/series/elastic_torsion/link2"] + [
        f"/series/{k}_mpa/{p}" for p in analytic["points"] for k in ("sigma", "tau")]
    for e in expected:
        assert rows[e] == n, e
    frames = frame_indices(analytic["t"], 50.0).size
    for e in ("/robot/links", "/robot/rigid", "/robot/housings", "/robot/skeleton", "/robot/ee/actual",
              "/robot/ee/desired", "/robot/ee/displayed"):
        assert rows[e] == frames, e
    assert rows["/events/task_cycle"] == 1
    for e in ("/robot/ee/desired_path", "/robot/ee/actual_path", "/fatigue/summary", "/fatigue/damage_per_plane/all",
              "/fatigue/damage_per_plane/critical", "/fatigue/utilisation_per_plane/all", "/fatigue/rainflow/matrix",
              "/fatigue/haigh/endurance", "/fatigue/haigh/cycles", "/overview"):
        assert e in static, e
    assert static["/series/joints/base"]["SeriesLines:names"] == ["base desired", "base motor", "base link"]
    assert result.recordings["run"].n_frames == frames
    done = subprocess.run([rerun_executable(), "rrd", "verify", str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-500:]


def test_time_series_carry_the_mcap_values_in_display_units(analytic, analytic_rrd):
    _, rows, _, temporal = read_rrd(analytic_rrd[0])["run"]
    ee = np.array(column(temporal, "/series/ee_error_mm", "Scalars:scalars"))
    np.testing.assert_allclose(ee, analytic["ee"][:, 6:10] * 1e3, rtol=1e-12, atol=1e-15)
    sigma = np.array(column(temporal, "/series/sigma_mpa/link1.root.c1", "Scalars:scalars"))[:, 0]
    np.testing.assert_allclose(sigma, analytic["stress"][:, 0] * 1e-6, rtol=1e-12, atol=1e-9)
    base = np.array(column(temporal, "/series/joints/base", "Scalars:scalars"))[:, 2]
    np.testing.assert_allclose(base, np.degrees(analytic["qa"][:, 0]), rtol=1e-12)
    times = np.array(column(temporal, "/series/ee_error_mm", "sim_time"))
    assert times[0] == 0 and times[-1] == int(T_S * 1e9)      # ns of sim time, exact


def test_fatigue_panel_shows_the_closed_form_damage_of_a_fully_reversed_stress(analytic, analytic_rrd):
    """sigma = Sa sin(2 pi f t), tau = 0: tau_phi = -sigma sin(2 phi)/2 peaks at 45 deg with amplitude
    Sa/2, Tresca gives sigma_a = Sa at sigma_m = 0, so sigma_D,a* = sigma_W. The run is one task
    cycle, so the panel shows its periodic steady state: the period closed on itself holds exactly
    N full cycles of that range (a whole-history count would give N - 1/2), so
    D = N (Sa / sigma_W)^k / N_D per task cycle (Miner original, eq. 5, 6, 8)."""
    mat = get_material("S355")
    n_cycles = F_HZ * T_S
    damage = n_cycles * (SA_PA / mat.sigma_W_pa) ** mat.k / mat.N_D
    _, _, static, _ = read_rrd(analytic_rrd[0])["run"]
    crit = static["/fatigue/damage_per_plane/critical"]
    assert crit["BarChart:abscissa"][0]["buffer"][0] in (45.0, 135.0)
    assert crit["BarChart:values"][0]["buffer"][0] == pytest.approx(damage, rel=1e-9)
    all_planes = np.array(static["/fatigue/damage_per_plane/all"]["BarChart:values"][0]["buffer"])
    assert all_planes.size == 180 and all_planes.max() == pytest.approx(damage, rel=1e-9)
    assert all_planes[0] == 0.0                              # phi = 0: tau_phi = tau = 0
    summary = analytic_rrd[1].recordings["run"]
    assert summary.critical_point == "link1.root.c1"
    assert summary.lifetime_s == pytest.approx(T_S / damage, rel=1e-9)
    text = static["/fatigue/summary"]["TextDocument:text"][0]
    assert f"{T_S / damage / 3600:.4g} h" in text and "link1.root.c1" in text


def test_deformed_links_show_the_elastic_tip_deflection_times_the_factor(analytic, tmp_path):
    """Polynomial Ritz functions have unit tip value, so link 1's tip moves by f (sum q_v, sum q_w)
    along its root frame's y and z axes (paper eq. 1), whatever the exaggeration factor f."""
    factor = 20.0
    out = tmp_path / "x20.rrd"
    result = review(analytic["mcap"], out, options=ReviewOptions(exaggeration=factor, fatigue=False))
    assert result.recordings["run"].exaggeration == factor
    _, _, _, temporal = read_rrd(out)["run"]
    links = column(temporal, "/robot/links", "LineStrips3D:strips")
    rigid = column(temporal, "/robot/rigid", "LineStrips3D:strips")
    idx = frame_indices(analytic["t"], 50.0)
    assert len(links) == idx.size
    names = analytic["elastic"]
    qv = [names.index(f"link1.v{k}") for k in (1, 2, 3)]
    qw = [names.index(f"link1.w{k}") for k in (1, 2, 3)]
    for i in (0, idx.size // 3, idx.size - 1):
        q0 = analytic["qa"][idx[i], 0]
        root, rigid_tip = np.array(rigid[i][0][0]), np.array(rigid[i][0][-1])
        x = (rigid_tip - root) / np.linalg.norm(rigid_tip - root)
        y = np.array([-math.sin(q0), math.cos(q0), 0.0])        # base about z, shoulder about -y
        z = np.cross(x, y)
        d = np.array(links[i][0][-1]) - rigid_tip
        qe = analytic["qe"][idx[i]]
        # rerun stores positions as float32: ~6e-8 m resolution at 1 m, twice in a difference
        assert d @ y == pytest.approx(factor * qe[qv].sum(), abs=3e-7)
        assert d @ z == pytest.approx(factor * qe[qw].sum(), abs=3e-7)
        assert abs(factor * qe[qv].sum()) > 1e3 * 3e-7 or abs(factor * qe[qw].sum()) > 1e3 * 3e-7


def test_default_exaggeration_makes_the_deflection_visible(analytic, analytic_rrd):
    s = analytic_rrd[1].recordings["run"]
    assert s.exaggeration >= 1.0
    from flexrobot_sim.review.shape3d import deformed_frames

    fr = deformed_frames(read_run(analytic["mcap"]), exaggeration=None, frame_rate_hz=50.0)
    assert fr.factor == s.exaggeration
    shown = fr.factor * fr.max_deflection_m
    longest = float(np.max(analytic["model"].data.l_L))
    assert 0.02 * longest <= shown <= 0.08 * longest      # a 1-2-5 step below 8 % of the longest link


def test_truncated_mcap_is_read_up_to_its_last_complete_record(tmp_path):
    whole = tmp_path / "whole.mcap"
    write_analytic_run(whole, chunk_size=1 << 15)       # small chunks, as a recorder flushing often
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    run = read_run(cut)
    full = read_run(whole)
    assert run.truncated and not full.truncated
    s, f = run.stream(topics.STRESS), full.stream(topics.STRESS)
    assert 0 < s.t_s.size < f.t_s.size
    np.testing.assert_array_equal(s.positions, f.positions[: s.t_s.size])
    from flexrobot_common.errors import UserError

    with pytest.raises(UserError, match="not a complete MCAP"):
        read_run(cut, allow_truncated=False)


def test_messages_with_trailing_padding_decode_like_exact_ones(analytic, tmp_path):
    """rclpy's serialize_message may append 4 bytes; the generic decoder takes those messages."""
    padded = tmp_path / "padded.mcap"
    write_analytic_run(padded, pad=b"\0\0\0\0")
    a, b = read_run(padded), read_run(analytic["mcap"])
    for topic in b.streams:
        for f in ("positions", "velocities", "accelerations", "effort"):
            np.testing.assert_array_equal(getattr(a.streams[topic], f), getattr(b.streams[topic], f))
        np.testing.assert_array_equal(a.streams[topic].t_s, b.streams[topic].t_s)


# --- a real simulated run -------------------------------------------------------------------------
def test_a_simulated_run_reviews_with_its_own_lifetime(tmp_path):
    from flexrobot_fatigue.accumulator import analyse_point
    from flexrobot_sim.bag import write_run_mcap
    from flexrobot_sim.robot import load_robot
    from flexrobot_sim.simulate import simulate

    res = simulate(load_robot(overrides=["trajectory.dwell=0.1"]), cycles=1)
    write_run_mcap(tmp_path / "sim.mcap", res)
    result = review(tmp_path / "sim.mcap", tmp_path / "sim.rrd")
    s = result.recordings["sim"]
    _, rows, static, _ = read_rrd(tmp_path / "sim.rrd")["sim"]
    assert rows["/series/ee_error_mm"] == res.t_s.size
    assert rows["/robot/links"] == frame_indices(res.t_s, 50.0).size
    assert s.exaggeration > 1.0 and not any("3D view" in n for n in s.notes)
    lives = {p: analyse_point(res.t_s, res.sigma_pa[:, i], res.tau_pa[:, i],
                              get_material(res.point_materials[p]), name=p).lifetime_s
             for i, p in enumerate(res.stress_point_names)}
    assert s.lifetime_s == min(lives.values())
    assert "/fatigue/summary" in static


# --- study --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    from flexrobot_sim.study.fatigue_stage import fatigue_task
    from flexrobot_sim.study.results import assemble, write_csv
    from flexrobot_sim.study.spec import grid, parse_study
    from flexrobot_sim.study.store import StudyStore

    d = tmp_path_factory.mktemp("study")
    (d / "runs").mkdir()
    spec = parse_study({"study": {"name": "review-test", "parameters": [
        {"key": "links.1.section.t", "label": "t1", "unit": "mm", "values": [0.002, 0.004]},
        {"key": "links.2.section.t", "label": "t2", "unit": "mm", "values": [0.002, 0.004]}],
        "reference": {"links.1.section.t": 0.004, "links.2.section.t": 0.004},
        "fatigue": {"required_life_h": 100.0}}})
    StudyStore.open(d, spec.spec_hash(), spec.canonical, resume=False).close()
    cfgs = grid(spec)
    stored = {}
    for cfg in cfgs:
        t1, t2 = cfg.params["links.1.section.t"], cfg.params["links.2.section.t"]
        name = f"runs/c{cfg.c:02d}.mcap"
        write_analytic_run(d / name, T=0.5, sa=(0.002 / t1) * 360e6)     # t1 = 2 mm: damaging, 4 mm: not
        stored[cfg.c] = dict(status="ok", mass_kg=5 + 300 * t1 + 200 * t2,
                             J_osc_m=1e-3 * (0.002 / t1 + 0.0015 / t2), t_task_s=0.5, mcap=name)
    m0 = 5 + 300 * 0.004 + 200 * 0.004
    first = assemble(spec, cfgs, stored, {}, m0)
    # the study's own fatigue stage on the candidates' runs
    fatigue = {r.c: fatigue_task(dict(c=r.c, out_dir=str(d), mcap=stored[r.c]["mcap"], point_materials={},
                                      angles_deg=spec.angles_deg, haigh=spec.haigh, miner=spec.miner))
               for r in first.candidates}
    assert all(f["status"] == "ok" for f in fatigue.values())
    result = assemble(spec, cfgs, stored, fatigue, m0)
    write_csv(result, d / "results.csv")
    return d, result


def test_study_recording_has_a_recording_per_run_each_with_the_overview(study_dir, tmp_path):
    d, result = study_dir
    out = tmp_path / "study.rrd"
    got = review(d, out, options=ReviewOptions(figures_dir=tmp_path / "figures"))
    summaries = got.recordings
    assert sorted(p.name for p in got.figures) == sorted(
        f"c{r.c:02d}_{k}.png" for r in result.candidates for k in ("fatigue", "motion"))
    recs = read_rrd(out)
    assert set(recs) == {"c01", "c02", "c03", "c04"}
    assert {app for app, *_ in recs.values()} == {STUDY_APP}       # one dataset in the viewer
    ok = [r for r in result.rows if r.ok]
    cands = result.candidates
    cand = {r.c for r in cands}
    assert any(math.isinf(r.lifetime_h) for r in cands) and any(math.isfinite(r.lifetime_h) for r in cands)
    for r in result.rows:
        name = f"c{r.c:02d}"
        _, rows, static, _ = recs[name]
        pts = static["/study/pareto/configurations"]
        assert sorted(pts["Points2D:labels"], key=int) == [str(x.c) for x in ok]
        assert len(pts["Points2D:positions"]) == len(ok)
        assert len(static["/study/pareto/front"]["LineStrips2D:strips"][0]) == 2 * len(cands) - 1
        assert sorted(static["/study/configuration_matrix/numbers"]["Points2D:labels"], key=int) == ["1", "2", "3", "4"]
        assert static["/study/pareto/current"]["Points2D:labels"] == [f"this recording: c={r.c}"]
        assert static["/study/configuration_matrix/current"]["Boxes2D:labels"] == [f"c={r.c}"]
        for x in cands:
            bar = static[f"/study/lifetime_h/bars/c{x.c}"]["LineStrips2D:labels"][0]
            assert bar.startswith(f"c={x.c}: ") and ("infinite" in bar) == math.isinf(x.lifetime_h)
        assert static["/study/lifetime_h/required"]["LineStrips2D:labels"] == ["required 100 h"]
        if result.chosen is not None:
            assert static["/study/pareto/chosen"]["Points2D:labels"] == [f"chosen: c={result.chosen.c}"]
        # the run itself; candidates carry a fatigue panel with the study's own lifetime
        assert rows["/series/ee_error_mm"] == int(round(0.5 * RATE_HZ)) + 1
        text = static["/fatigue/summary"]["TextDocument:text"][0]
        assert ("Fatigue (Algorithm 2)" in text) == (r.c in cand), (r.c, text)
        if r.c in cand:
            assert summaries[name].lifetime_s / 3600.0 == pytest.approx(r.lifetime_h, rel=1e-12)
            assert summaries[name].critical_point == r.critical_point


def test_study_runs_can_be_left_out(study_dir, tmp_path):
    d, result = study_dir
    review(d, tmp_path / "cands.rrd", options=ReviewOptions(runs="candidates"))
    assert set(read_rrd(tmp_path / "cands.rrd")) == {f"c{r.c:02d}" for r in result.candidates}
    review(d, tmp_path / "none.rrd", options=ReviewOptions(runs="none"))
    recs = read_rrd(tmp_path / "none.rrd")
    assert set(recs) == {"study"}
    _, rows, static, _ = recs["study"]
    assert "/study/pareto/configurations" in static and "/study/pareto/current" not in static
    assert not rows                                               # nothing over time: no run in it


def test_a_real_study_directory_reviews_with_the_study_lifetimes(tmp_path):
    """`flexrobot study` on a 2 x 2 grid, then `flexrobot review DIR`: every run is in the file and
    the candidates' fatigue panels give the lifetimes of results.csv."""
    from flexrobot_sim.cli import main
    from flexrobot_sim.study.results import read_csv

    spec = tmp_path / "small.yaml"
    spec.write_text(
        "study:\n  name: small\n  set: {trajectory.dwell: 0.1}\n  parameters:\n"
        "    - {key: links.1.section.t, label: t1, unit: mm, values: [0.002, 0.004]}\n"
        "    - {key: links.2.section.t, label: t2, unit: mm, values: [0.002, 0.004]}\n"
        "  reference: {links.1.section.t: 0.004, links.2.section.t: 0.004}\n")
    d = tmp_path / "study"
    assert main(["study", str(spec), "-o", str(d), "--workers", "1"]) == 0
    assert main(["review", str(d)]) == 0
    rows = read_csv(d / "results.csv")
    recs = read_rrd(d / "review.rrd")
    assert set(recs) == {f"c{int(r['c']):02d}" for r in rows}
    for r in rows:
        _, _, static, _ = recs[f"c{int(r['c']):02d}"]
        text = static["/fatigue/summary"]["TextDocument:text"][0]
        if r["pareto"] == "1":
            life = float(r["lifetime_h"])
            assert ("**Lifetime: infinite**" in text) == math.isinf(life)
            assert f"`{r['critical_point']}` **(critical)**" in text


# --- CLI ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("argv, message", [
    (["review", "no/such.mcap", "-o", "x.rrd"], "does not exist"),
    (["review", "{mcap}", "-o", "{tmp}/x.txt"], "must end in .rrd"),
    (["review", "{mcap}", "--connect", "not an address"], "not a viewer address"),
    (["review", "{tmp}", "-o", "{tmp}/x.rrd"], "not a study directory"),
    (["review", "{mcap}", "--haigh", "walker"], "unknown Haigh method"),
    (["review", "{mcap}", "--material", "unobtainium"], "unobtainium"),
])
def test_cli_user_errors_are_one_line_and_exit_2(analytic, tmp_path, capsys, argv, message):
    from flexrobot_sim.cli import main

    argv = [a.format(mcap=analytic["mcap"], tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("flexrobot: error: ") and message in err and err.count("\n") == 1


def test_cli_writes_next_to_the_input_by_default(analytic, tmp_path, capsys):
    from flexrobot_sim.cli import main

    src = tmp_path / "r.mcap"
    src.write_bytes(analytic["mcap"].read_bytes())
    assert main(["review", str(src), "--no-fatigue", "--frame-rate", "10"]) == 0
    assert "r.rrd" in capsys.readouterr().out
    _, rows, static, _ = read_rrd(tmp_path / "r.rrd")["r"]
    assert rows["/robot/links"] == frame_indices(analytic["t"], 10.0).size
    assert "/fatigue/damage_per_plane/all" not in static


def test_figures_of_a_run(analytic, study_dir, tmp_path):
    import struct as _struct

    def png_size(path):
        head = path.read_bytes()[:24]
        assert head[:8] == b"\x89PNG\r\n\x1a\n"
        return _struct.unpack(">II", head[16:24])

    result = review(analytic["mcap"], tmp_path / "r.rrd", options=ReviewOptions(figures_dir=tmp_path / "f"))
    assert sorted(p.name for p in result.figures) == ["run_fatigue.png", "run_motion.png"]
    assert png_size(tmp_path / "f" / "run_fatigue.png") == (1430, 1040)      # 11 x 8 in at 130 dpi
    assert png_size(tmp_path / "f" / "run_motion.png") == (1430, 780)
    d, study = study_dir
    result = review(d, tmp_path / "s.rrd", options=ReviewOptions(figures_dir=tmp_path / "g", runs="none"))
    assert result.figures == []                                  # no runs reviewed, no run figures


@pytest.mark.filterwarnings("ignore:RRD file has no footer")     # the server's file is still open
def test_live_logger_and_review_stream_to_a_viewer(headless_viewer, analytic):
    from flexrobot_sim.review.live import LiveLogger, LiveStudyLogger
    from flexrobot_sim.robot import load_robot
    from flexrobot_sim.simulate import stream

    addr, path = headless_viewer
    robot = load_robot(overrides=["trajectory.dwell=0.1"])
    n = 0
    with LiveLogger(addr, name="live-sim", robot=robot) as live:
        for chunk in stream(robot, chunk_s=0.1, cycles=1):
            live.log(chunk)
            n += chunk.t_s.size
    study = LiveStudyLogger(addr, m0_kg=7.0, name="live-study")
    for c, (m, j) in enumerate([(6.0, 2e-3), (7.0, 1e-3), (8.0, 1.5e-3)], start=1):
        study.configuration({"c": c, "status": "ok", "mass_kg": m, "J_osc_m": j})
    study.fatigue({"c": 2, "status": "ok", "lifetime_s": 7200.0})
    study.close()
    assert review(analytic["mcap"], None, connect=addr).output is None     # to the viewer only

    def ready(recs):
        return ("live-sim" in recs and recs["live-sim"][1]["/series/ee_error_mm"] >= n
                and "live-study" in recs and "/study/summary" in recs["live-study"][2]
                and "run" in recs and "/fatigue/summary" in recs["run"][2])

    recs = _received(path, ready)
    assert set(recs) == {"live-sim", "live-study", "run"}
    app, rows, static, _ = recs["live-sim"]
    assert app == RUN_APP
    assert rows["/series/ee_error_mm"] == n and rows["/series/sigma_mpa/link1.root.c1"] == n
    assert rows["/robot/links"] > 0 and rows["/robot/ee/actual_path"] > 0
    assert "deformation shown x" in static["/overview"]["TextDocument:text"][0]
    app, _, static, _ = recs["live-study"]
    assert app == STUDY_APP
    labels = static["/study/pareto/configurations"]["Points2D:labels"]
    assert labels == ["1", "2: 2 h", "3"]       # c=3 is dominated by c=2 (heavier and worse)
    colors = static["/study/pareto/configurations"]["Points2D:colors"]
    assert colors[0] == colors[1] != colors[2]
    assert recs["run"][1]["/series/ee_error_mm"] == analytic["n"]
