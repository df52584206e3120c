"""Quality criteria of paper sec. 3.2 (issue 19): closed forms for each criterion, the rigid limit,
the stop-gap end-effector pose, the study's objectives and bad input."""

import dataclasses
import json
import math
import sys

import numpy as np
import pytest
import yaml
from helpers import RigidArm, default_spec
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from flexrobot_common import topics
from flexrobot_common.mcap_reader import read_mcap
from flexrobot_sim import criteria as C
from flexrobot_sim.cli import main
from flexrobot_sim.dynamics.end_effector import end_effector_pose_series
from flexrobot_sim.dynamics.model import build_model
from flexrobot_sim.robot import load_robot, parse_robot
from flexrobot_sim.simulate import concat_results, simulate, stream, with_criteria
from flexrobot_sim.streams import SimStreamEncoder
from flexrobot_sim.study.pareto import pareto_mask
from flexrobot_sim.study.results import assemble, read_csv
from flexrobot_sim.study.runner import Progress, run_study
from flexrobot_sim.study.spec import grid, load_study
from flexrobot_sim.study.store import StudyStore

SHORT_MOVE = {"trajectory.waypoints": [[0.0, 0.3, -0.6], [0.5, 0.5, -0.9]], "trajectory.dwell": 0.15}


def run_meta(path) -> dict:
    """The META_RUN record of an MCAP run file."""
    return read_mcap(path, wanted=[]).metadata[topics.META_RUN]


# --- orientation error --------------------------------------------------------------------------
ANGLES = [1e-9, 1e-6, 0.3, 1.0, 2.0, math.pi - 1e-7, math.pi]


@pytest.mark.parametrize("angle", ANGLES)
def test_orientation_error_of_a_pure_rotation_is_its_angle(angle):
    """R_a = R_d Rot(u, angle) and R_a = Rot(u, angle) R_d (body and world axis): the error is the
    angle to 1e-12 (arccos((tr - 1) / 2) misses 1e-9 by ~1e-8, and near pi by ~1e-8 too)."""
    rng = np.random.default_rng(7)
    u = rng.normal(size=(8, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    turn = Rotation.from_rotvec(u * angle).as_matrix()
    R_d = Rotation.random(8, random_state=3).as_matrix()
    for R_a in (R_d @ turn, turn @ R_d):
        err = C.rotation_angle_rad(R_d, R_a)
        np.testing.assert_allclose(err, angle, rtol=0, atol=1e-12)


def test_orientation_error_does_not_depend_on_the_euler_convention():
    """The same two frames given by extrinsic xyz Cardan angles and by intrinsic ZXZ Euler angles
    (different numbers, same matrices) give the same error; the Euler-angle differences disagree."""
    R_d = Rotation.from_euler("xyz", [0.4, -0.2, 1.1])
    R_a = R_d * Rotation.from_rotvec([0.0, 0.05, 0.0])
    by_xyz = C.rotation_angle_rad(Rotation.from_euler("xyz", R_d.as_euler("xyz")).as_matrix(),
                                  Rotation.from_euler("xyz", R_a.as_euler("xyz")).as_matrix())
    by_zxz = C.rotation_angle_rad(Rotation.from_euler("ZXZ", R_d.as_euler("ZXZ")).as_matrix(),
                                  Rotation.from_euler("ZXZ", R_a.as_euler("ZXZ")).as_matrix())
    np.testing.assert_allclose([by_xyz[0], by_zxz[0]], 0.05, rtol=0, atol=1e-12)
    d_xyz = np.linalg.norm(R_a.as_euler("xyz") - R_d.as_euler("xyz"))
    d_zxz = np.linalg.norm(R_a.as_euler("ZXZ") - R_d.as_euler("ZXZ"))
    assert abs(d_xyz - d_zxz) > 1e-3            # a difference of Euler angles would depend on it


# --- settling time and residual vibration of a damped single mode ------------------------------
F_HZ, ZETA, A_M, TOL_M, RATE_HZ = 7.3, 0.04, 0.004, 0.0005, 1000.0


def decay(t):
    """A e^{-zeta w t} cos(w_d t): one damped mode released at rest from amplitude A at t = 0."""
    w = 2 * math.pi * F_HZ
    return A_M * np.exp(-ZETA * w * t) * np.cos(w * math.sqrt(1 - ZETA**2) * t)


def analytic_settling_time() -> float:
    """The last time |decay| leaves the band: on the last extremum outside it, the root of
    |decay(t)| = tol before the following zero (extrema at tan(w_d t) = -sigma / w_d)."""
    w = 2 * math.pi * F_HZ
    wd, sigma = w * math.sqrt(1 - ZETA**2), ZETA * w
    ext = (np.arctan(-sigma / wd) + np.pi * np.arange(1, 400)) / wd
    ext = np.concatenate([[0.0], ext])
    k = int(np.flatnonzero(np.abs(decay(ext)) > TOL_M)[-1])
    zero = (math.pi / 2 + math.pi * np.ceil((wd * ext[k] - math.pi / 2) / math.pi + 1e-12)) / wd
    return brentq(lambda t: abs(float(decay(np.array(t)))) - TOL_M, ext[k], zero, xtol=1e-15)


@pytest.mark.parametrize("t_stop", [0.0, 0.3137])
def test_damped_mode_settles_at_the_analytic_time_within_one_sample(t_stop):
    """The move stops at t_stop, the error rings in a fixed direction about a static sag; the
    settling time is the analytic leaving time of the 0.5 mm band, within one sample after it."""
    t = np.arange(0, int(4.0 * RATE_HZ) + 1) / RATE_HZ
    u = np.array([0.6, 0.0, 0.8])
    sag = np.array([0.0, 0.002, -0.01])
    ring = np.where(t >= t_stop, decay(np.clip(t - t_stop, 0.0, None)), A_M)
    err = sag + ring[:, None] * u
    windows = np.array([[t_stop, 4.0]])
    exact = analytic_settling_time()
    for rest in ([sag], None):          # about the static sag, or about the dwell's last sample
        ts, settled = C.settling_times(t, err, windows, TOL_M, rest)
        assert settled[0] and 0.0 <= ts[0] - exact < 1.0 / RATE_HZ, (ts[0], exact)
    # peak-to-peak in the dwell: A down to the first trough (damped), along u; the samples miss
    # an off-grid extremum by at most (w dt / 2)^2 / 2 = 3e-4 of it
    w = 2 * math.pi * F_HZ
    wd, sigma = w * math.sqrt(1 - ZETA**2), ZETA * w
    t1 = (np.arctan(-sigma / wd) + np.pi) / wd
    assert C.J_residual(t, err, windows) == pytest.approx(A_M - float(decay(np.array(t1))), rel=5e-4)
    # a band it never reaches inside the dwell: the whole dwell, flagged as a lower bound
    ts, settled = C.settling_times(t, err, np.array([[t_stop, t_stop + 0.2]]), TOL_M, [sag])
    assert not settled[0] and ts[0] == pytest.approx(0.2)


@pytest.mark.parametrize("cloud", ["ringing", "random", "collinear", "coplanar", "duplicates", "few"])
def test_diameter_on_the_hull_is_the_largest_pairwise_distance(cloud):
    """J_residual's diameter compares only the convex hull's vertices; it must equal the largest
    distance over all pairs (scipy's pdist), also for the flat clouds Qhull cannot hull."""
    from scipy.spatial.distance import pdist

    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 0.5, 800)[:, None]
    pts = {
        "ringing": 0.02 + 1e-3 * np.exp(-3 * t) * np.hstack([np.sin(60 * t), np.cos(45 * t), np.sin(30 * t)]),
        "random": rng.normal(size=(600, 3)),
        "collinear": t * np.array([1.0, -2.0, 0.5]),
        "coplanar": np.column_stack([rng.random((300, 2)), np.full(300, 0.3)]),
        "duplicates": np.repeat(rng.random((10, 3)), 40, axis=0),
        "few": rng.random((5, 3)),
    }[cloud]
    assert C._diameter(pts) == pytest.approx(pdist(pts).max(), rel=1e-14, abs=0.0)


def test_rms_and_maximum_of_a_known_error():
    """|e| = a |sin(2 pi f t)| over whole periods: RMS a / sqrt(2), maximum a."""
    t = np.arange(0, 2000) / 1000.0
    e = np.zeros((t.size, 3))
    e[:, 1] = 0.003 * np.sin(2 * np.pi * 5.0 * t)
    assert C.J_osc_rms(e) == pytest.approx(0.003 / math.sqrt(2), rel=1e-12)
    assert C.J_osc_pos_max(e) == pytest.approx(0.003, rel=1e-9)


def test_settle_tol_must_be_positive():
    for bad in (0.0, -1e-3, math.nan, math.inf, True, "0.5mm"):
        with pytest.raises(C.UserError, match="settle_tol"):
            C.settling_times(np.zeros(2), np.zeros((2, 3)), np.array([[0.0, 1.0]]), bad)


def test_dwell_windows_of_the_trajectory():
    robot = load_robot(None, {**SHORT_MOVE, "trajectory.dwell": [0.15, 0.25]})
    tr = robot.trajectory(cycles=2)
    w, wp = C.dwell_windows(tr.segment_start_s, tr.segment_times_s, tr.dwell_s, tr.t_cycle_s, 2)
    T0, T1 = tr.segment_times_s
    expect = np.array([[T0, T0 + 0.25], [T0 + 0.25 + T1, tr.t_cycle_s]])
    np.testing.assert_allclose(w, np.vstack([expect, expect + tr.t_cycle_s]), rtol=0, atol=1e-12)
    assert wp.tolist() == [1, 0, 1, 0]
    qd, dqd, _ = tr.sample(w.ravel())
    np.testing.assert_allclose(dqd, 0.0, atol=1e-12)        # the arm is commanded to rest there


# --- the end-effector pose (stop-gap) -----------------------------------------------------------
def test_end_effector_pose_series_positions_and_frames():
    robot = load_robot()
    m = build_model(robot)
    rng = np.random.default_rng(1)
    Q = rng.normal(scale=0.3, size=(40, m.n))
    Q[:, 2 * m.nj:] *= 1e-3                             # elastic coordinates of realistic size
    r, R = end_effector_pose_series(Q, m.data)
    np.testing.assert_allclose(r, m.end_effector_series(Q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    # the rigid arm at q_e = 0: the frame is the product of the joint rotations (test_sim_rigid)
    Q[:, 2 * m.nj:] = 0.0
    _, R0 = end_effector_pose_series(Q, m.data)
    arm = RigidArm(robot)
    for q, Rk in zip(Q[:5, m.nj:2 * m.nj], R0[:5], strict=True):
        np.testing.assert_allclose(Rk, arm.bodies(q)[0][-1][2], atol=1e-12)


# --- simulated runs -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rigid_limit():
    """The stiff-gear robot of test_sim_rigid with every elastic coordinate frozen (no shape functions)."""
    spec = default_spec()
    for j in spec["joints"]:
        j["gearbox"]["stiffness"] = 1e9
        j["gearbox"]["damping"] = 1e3
    spec["simulation"]["static_start"] = False
    spec["simulation"]["shape_functions"] = {"v": 0, "w": 0, "theta": 0}
    robot = parse_robot(spec)
    return robot, simulate(robot, rate_hz=500.0)


def test_rigid_limit_has_no_elastic_error_and_the_error_is_the_tracking_lag(rigid_limit):
    robot, res = rigid_limit
    assert res.q_e.shape[1] == 0
    crit = res.criteria
    assert crit.J_elastic < 1e-9
    arm = RigidArm(robot)               # independent forward kinematics of the rigid arm
    lag = np.array([arm.bodies(qd)[1] - arm.bodies(qa)[1] for qd, qa in zip(res.q_d_rad, res.q_A_rad, strict=True)])
    assert crit.J_osc_pos_max == pytest.approx(np.linalg.norm(lag, axis=1).max(), rel=1e-12)
    assert crit.J_osc_pos_max > 1e-3 and crit.J_osc_pos_max == res.J_osc_m
    assert crit.J_osc_rms == pytest.approx(math.sqrt(np.mean(np.sum(lag**2, axis=1))), rel=1e-10)


@pytest.fixture(scope="module")
def elastic_run():
    return simulate(load_robot(None, SHORT_MOVE), rate_hz=500.0, cycles=2)


def test_elastic_robot_criteria(elastic_run):
    res = elastic_run
    c = res.criteria
    # the structure's part: the same q_A with the elastic coordinates at zero
    m = build_model(load_robot(None, SHORT_MOVE))
    Q = np.hstack([res.q_M_rad, res.q_A_rad, np.zeros_like(res.q_e)])
    assert c.J_elastic == pytest.approx(np.linalg.norm(res.ee_actual_m - m.end_effector_series(Q), axis=1).max(),
                                        rel=1e-12)
    assert c.J_elastic > 1e-4                           # the links do bend
    assert 0 < c.J_osc_rms < c.J_osc_pos_max
    assert 0 < c.J_osc_rot_max < 0.5 and 0 < c.J_residual <= 2 * c.J_osc_pos_max
    assert len(c.dwell_windows_s) == 4 and 0 < c.t_settle <= 0.15 + 1e-9


def test_criteria_of_chunks_equal_the_whole_run(elastic_run):
    """stream() chunks: concat_results and the stream encoder (the sim node's run_info) give the
    criteria of the whole run (the dwells span chunk boundaries)."""
    robot = load_robot(None, SHORT_MOVE)
    chunks = list(stream(robot, chunk_s=0.07, cycles=2, rate_hz=500.0))
    whole = elastic_run.criteria
    joined = concat_results(chunks).criteria
    enc = SimStreamEncoder.from_result(chunks[0])
    for ch in chunks:
        enc.encode(ch)
    live = json.loads(enc.run_info(chunks[-1], final=True)[topics.META_RUN]["criteria"])
    for name in C.RUN_CRITERIA:
        assert getattr(joined, name) == pytest.approx(getattr(whole, name), rel=1e-12, abs=1e-15), name
        assert live[name] == pytest.approx(getattr(whole, name), rel=1e-12, abs=1e-15), name
    assert with_criteria(elastic_run, 0.02).criteria.t_settle < whole.t_settle     # a wider band settles sooner


def test_criteria_in_the_run_file_and_simulate_json(tmp_path, capsys):
    out = tmp_path / "run.mcap"
    code = main(["simulate", "--set", "trajectory.waypoints=[[0.0,0.3,-0.6],[0.5,0.5,-0.9]]",
                 "--set", "trajectory.dwell=0.15", "--rate", "500", "--settle-tol", "0.001", "-o", str(out),
                 "--json"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    meta = run_meta(out)
    stored = json.loads(meta["criteria"])
    assert stored == doc["criteria"] and stored["settle_tol_m"] == 0.001
    assert stored["J_osc_pos_max"] == doc["J_osc_m"] == float(meta["J_osc_m"])
    assert set(C.RUN_CRITERIA) <= set(stored)


def test_review_overview_lists_the_criteria_and_marks_the_dwells(elastic_run, tmp_path):
    """`flexrobot review run.mcap`: the overview names every criterion, and the residual-vibration
    windows are a pulse on the error plot: as high as the largest error inside them, 0 outside."""
    # rerun and the review are heavy imports that only this test needs
    from rerun_helpers import read_rrd

    from flexrobot_sim.bag import write_run_mcap
    from flexrobot_sim.review.options import ReviewOptions
    from flexrobot_sim.review.review import review

    mcap = tmp_path / "run.mcap"
    write_run_mcap(mcap, elastic_run)
    review(mcap, tmp_path / "run.rrd", options=ReviewOptions(fatigue=False, frame_rate_hz=5.0))
    _, rows, static, temporal = read_rrd(tmp_path / "run.rrd")["run"]
    text = static["/overview"]["TextDocument:text"][0]
    c = elastic_run.criteria
    for name in C.RUN_CRITERIA:
        assert f"- {name}: " in text, name
    assert f"- J_residual: {c.J_residual * 1e3:.4g} mm" in text
    entity = "/series/ee_error_mm/residual_windows"
    assert rows[entity] == elastic_run.t_s.size
    pulse = np.array([v for cols in temporal[entity] for v in cols["Scalars:scalars"]])[:, 0]
    inside = np.zeros(elastic_run.t_s.size, bool)
    for lo, hi in c.dwell_windows_s:
        inside |= (elastic_run.t_s >= lo - 1e-9) & (elastic_run.t_s <= hi + 1e-9)
    norm_mm = np.linalg.norm(elastic_run.ee_error_m, axis=1) * 1e3
    assert inside.any() and (~inside).any()
    np.testing.assert_allclose(pulse, np.where(inside, norm_mm[inside].max(), 0.0), rtol=1e-12)


# --- the study's objectives ---------------------------------------------------------------------
def test_study_objectives_choose_the_pareto_columns(tmp_path):
    """objectives: [J_m, J_residual]: results.csv's pareto column is pareto_mask of those two
    columns, each run's criteria are those in its MCAP; the same stored runs assembled with
    [J_m, J_elastic] give that pair's front, which here is not the J_osc front."""
    path = tmp_path / "study.yaml"
    K1, K2 = "links.1.section.t", "links.2.section.t"
    path.write_text(yaml.safe_dump({"study": {
        "name": "residual", "set": SHORT_MOVE, "objectives": ["J_m", "J_residual"],
        "parameters": [{"key": K1, "label": "t1", "unit": "mm", "values": [0.003, 0.004]},
                       {"key": K2, "label": "t2", "unit": "mm", "values": [0.0015, 0.002]}],
        "reference": {K1: 0.004, K2: 0.004}, "simulate": {"warmup_cycles": 0, "rate_hz": 200.0},
        "fatigue": {"required_life_h": 1000.0, "angles_deg": [0.0, 180.0, 15.0]}}}))
    spec = load_study(path)
    assert spec.objectives == ("J_m", "J_residual")
    run = run_study(spec, tmp_path / "out", workers=2, progress=Progress(enabled=False))
    rows = read_csv(run.csv_path)
    assert all(r["status"] == "ok" for r in rows)

    def front(*columns):
        return pareto_mask(np.array([[float(r[c]) for c in columns] for r in rows])).tolist()

    assert [r["pareto"] == "1" for r in rows] == front("J_m_percent", "J_residual_m")
    for r in rows:              # the CSV holds each run's criteria as stored in its MCAP
        stored = json.loads(run_meta(run.out_dir / "runs" / f"c0{r['c']}.mcap")["criteria"])
        for name in C.RUN_CRITERIA:
            assert float(r[C.CRITERIA[name].column]) == stored[name], name
    report = run.report_path.read_text()
    assert "J_residual [mm]" in report and "Pareto front of J_m and J_residual" in report
    store = StudyStore(run.out_dir / "study.sqlite")
    try:
        other = dataclasses.replace(spec, objectives=("J_m", "J_elastic"))
        res = assemble(other, grid(other), store.configs(), {}, float(store.get_meta("m0_kg")))
    finally:
        store.close()
    assert [r.pareto for r in res.rows] == front("J_m_percent", "J_elastic_m") != front("J_m_percent", "J_osc_m")


# --- bad input ----------------------------------------------------------------------------------
def _one_line(code, err, *fragments):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexrobot: error: "), err
    for f in fragments:
        assert f in lines[0], lines[0]


@pytest.mark.parametrize("extra, fragments", [
    ({"objectives": ["J_m", "J_wobble"]}, ("unknown criterion", "J_wobble", "J_residual")),
    ({"objectives": ["J_m"]}, ("at least two",)),
    ({"objectives": ["J_m", "J_osc", "J_osc_pos_max"]}, ("repeated",)),
    ({"simulate": {"settle_tol_m": 0}}, ("settle_tol_m", "positive")),
    ({"simulate": {"settle_tol_m": -0.001}}, ("settle_tol_m", "positive")),
])
def test_bad_objectives_and_settle_tol_in_the_study(tmp_path, capsys, extra, fragments):
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump({"study": {"name": "bad", **extra,
                                              "parameters": [{"key": "links.1.section.t", "values": [0.002]}]}}))
    code = main(["study", str(path), "-o", str(tmp_path / "out")])
    _one_line(code, capsys.readouterr().err, *fragments)
    assert not (tmp_path / "out" / "study.sqlite").exists()


@pytest.mark.parametrize("value", ["0", "-0.0005", "nan"])
def test_bad_settle_tol_of_simulate(tmp_path, capsys, value):
    code = main(["simulate", "--settle-tol", value, "-o", str(tmp_path / "run.mcap")])
    _one_line(code, capsys.readouterr().err, "--settle-tol")
    assert not (tmp_path / "run.mcap").exists()


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))


def test_streamed_rms_equals_whole_run_rms_to_the_bit():
    # the live sim node streams chunks of any length; its run_info must equal the offline recording's
    rng = np.random.default_rng(7)
    n = 3 * C.RMS_BLOCK + 123
    err = rng.normal(scale=1e-2, size=(n, 3))
    t = np.arange(n) * 1e-3
    acc = C.CriteriaAccumulator(np.zeros((0, 2)))
    i = 0
    while i < n:
        k = int(rng.integers(1, 2 * C.RMS_BLOCK))
        acc.update(t[i:i + k], err[i:i + k], np.zeros(min(k, n - i)), err[i:i + k])
        i += k
    assert acc.result().J_osc_rms == C.J_osc_rms(err)
    assert C.J_osc_rms(err) == pytest.approx(np.sqrt(np.mean(np.sum(err**2, axis=1))), rel=1e-14)
