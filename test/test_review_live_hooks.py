"""`flexrobot simulate --rerun ADDR` and `flexrobot study --rerun ADDR` stream to a viewer as they run.

A headless `rerun --save` server (conftest's fixture) receives the streams; the saved .rrd is read
back and its entities and row counts are checked against the run's samples and the study's
configurations; the live run prints and writes exactly what a run without --rerun does.
"""

import collections
import json
import math

import numpy as np
import pytest
import rerun as rr
from rerun_helpers import _received

from flexrobot_sim.cli import main
from flexrobot_sim.review.blueprint import RUN_APP, STUDY_APP
from flexrobot_sim.review.shape3d import frame_indices

SHORT = "trajectory.dwell=0.1"          # the default robot and load case, shorter pauses
NO_FOOTER = "ignore:RRD file has no footer"     # the server's file is still open while it is read


@pytest.fixture
def viewer(headless_viewer):
    """conftest's `rerun --port P --save FILE` server: (address, FILE)."""
    return headless_viewer


def static_history(path, recording: str, entity: str, component: str) -> list:
    """Every value a static component was logged with, in the order the viewer received them."""
    reader = rr.chunk.RrdReader(path)
    out = []
    for store in reader.recordings():
        chunks = [(c, c.to_record_batch()) for c in reader.stream(store=store).to_chunks()]
        names = [rb.column("RecordingInfo:name").to_pylist()[-1][0] for c, rb in chunks
                 if c.entity_path == "/__properties" and "RecordingInfo:name" in rb.schema.names]
        if names[-1:] == [recording]:
            out += [v for c, rb in chunks if c.is_static and c.entity_path == entity
                    for v in rb.column(component).to_pylist()]
    return out


@pytest.mark.filterwarnings(NO_FOOTER)
def test_simulate_streams_every_sample_and_prints_what_a_plain_run_prints(viewer, tmp_path, capsys):
    from flexrobot_sim.robot import load_robot

    addr, path = viewer
    outputs = {}
    for mode, extra in (("plain", []), ("live", ["--rerun", addr])):
        (tmp_path / mode).mkdir()
        run = tmp_path / mode / "run.mcap"
        assert main(["simulate", "--set", SHORT, "--json", "-o", str(run), *extra]) == 0
        s = json.loads(capsys.readouterr().out)
        for k in ("wall_s", "real_time_factor", "output"):      # wall-clock and the path differ, nothing else
            del s[k]
        outputs[mode] = s, run.read_bytes()
    (plain, plain_bag), (live, live_bag) = outputs["plain"], outputs["live"]
    assert live == plain                    # J_osc, mass, peak stresses: the same floats to the last digit
    assert live["J_osc_m"] > 0 and live["peak_stress_pa"]
    assert live_bag == plain_bag            # the chunks joined are the whole run, bit for bit

    name, n = load_robot(overrides=[SHORT]).name, plain["samples"]
    recs = _received(path, lambda r: name in r and r[name][1]["/series/ee_error_mm"] >= n
                     and "/overview" in r[name][2])
    assert set(recs) == {name}
    app, rows, static, temporal = recs[name]
    assert app == RUN_APP
    series = [e for e in rows if e.startswith("/series/")]
    assert {"/series/ee_error_mm", "/series/joints/base", "/series/sigma_mpa/link1.root.c1",
            "/series/elastic_bending/link2"} <= set(series)
    for e in series:
        assert rows[e] == n, e                                  # one row per sample
    t_ns = np.array([t for cols in temporal["/series/ee_error_mm"] for t in cols["sim_time"]])
    # 1 kHz, each sample once, in order (rerun truncates float seconds to ns: within 1 ns)
    assert np.all(np.diff(t_ns) > 0) and np.abs(t_ns - np.arange(n) * 1_000_000).max() <= 1
    ee = np.array([v for cols in temporal["/series/ee_error_mm"] for v in cols["Scalars:scalars"]])
    assert ee[:, 3].max() == pytest.approx(plain["J_osc_m"] * 1e3, rel=1e-12)
    # 3D: frames at 25 Hz of sim time within each 0.1 s chunk
    t = np.arange(n) / 1000.0
    frames = sum(frame_indices(t[i:i + 100], 25.0).size for i in range(0, n, 100))
    for e in ("/robot/links", "/robot/ee/actual", "/robot/ee/desired"):
        assert rows[e] == frames, e
    assert rows["/robot/ee/actual_path"] == math.ceil(n / 100)  # the trail, once per chunk
    text = static["/overview"]["TextDocument:text"][0]
    assert f"{math.ceil(n / 100)} chunks, {n} samples streamed" in text and "deformation shown x" in text


@pytest.mark.filterwarnings(NO_FOOTER)
def test_study_streams_each_configuration_and_lifetime_as_it_is_committed(viewer, tmp_path, capsys):
    from flexrobot_sim.study.results import read_csv

    addr, path = viewer
    spec = tmp_path / "live.yaml"
    spec.write_text(                       # 2 x 1 grid; cycles and rate from the robot file
        "study:\n  name: live-hooks\n  set: {trajectory.dwell: 0.1}\n  parameters:\n"
        "    - {key: links.1.section.t, label: t1, unit: mm, values: [0.002, 0.004]}\n"
        "    - {key: links.2.section.t, label: t2, unit: mm, values: [0.004]}\n"
        "  reference: {links.1.section.t: 0.004, links.2.section.t: 0.004}\n")
    d = tmp_path / "study"
    assert main(["study", str(spec), "-o", str(d), "--workers", "1", "--rerun", addr]) == 0
    capsys.readouterr()
    rows = read_csv(d / "results.csv")
    ok = [r for r in rows if r["status"] == "ok"]
    lives = {int(r["c"]): float(r["lifetime_h"]) for r in rows if r["lifetime_h"] != ""}
    assert len(rows) == len(ok) == 2 and lives            # both simulated; candidates with lifetimes

    recs = _received(path, lambda r: "live-hooks" in r and "/study/results" in r["live-hooks"][2])
    assert set(recs) == {"live-hooks"}                      # the parent's recording only
    app, temporal_rows, _, _ = recs["live-hooks"]
    assert app == STUDY_APP and not temporal_rows
    labels = static_history(path, "live-hooks", "/study/pareto/configurations", "Points2D:labels")
    # live: a point more with each configuration, the same points again with each lifetime; then the
    # final overview from results.csv: one point per configuration in the Pareto view every time
    assert [len(x) for x in labels] == [1, 2] + [2] * len(lives) + [2]

    def label(c):
        life = lives.get(c)
        return f"{c}" if life is None else f"{c}: {'inf' if math.isinf(life) else f'{life:.3g}'} h"
    assert sorted(labels[-2]) == sorted(label(int(r["c"])) for r in ok)
    assert sorted(labels[-1]) == sorted(r["c"] for r in ok)
    titles = static_history(path, "live-hooks", "/study/pareto/axes/titles", "Points2D:labels")
    assert all("mass change J_m [%]" in x for x in titles)   # J_m from the study's m_0 while live
    summaries = static_history(path, "live-hooks", "/study/summary", "TextDocument:text")
    n_front = sum(r["pareto"] == "1" for r in rows)
    assert summaries[-2][0].endswith(f"2 configurations done, 2 simulated, {n_front} on the Pareto front so "
                                     f"far, {len(lives)} lifetimes estimated.")
    assert summaries[-1][0].startswith("# Design study: live-hooks")     # the report, at the end
    counts = collections.Counter(x[0].startswith("# Study running") for x in summaries)
    assert counts == {True: 2 + len(lives), False: 1}
