"""Lifetime of a candidate design (paper section 5.2): Algorithm 2 at each critical point.

The stresses are read back from the candidate's saved run (DIR/runs/cNN.mcap), so the
fatigue stage needs nothing but the study directory. The run's last task cycle, after the
warm-up cycles, is analysed as the periodic steady state of the load case (damage per cycle,
lifetime = t_cycle / D_cycle; flexrobot_fatigue.series_analysis); a run that marks no task
cycle is counted as a whole history. The lifetime of a configuration is the minimum over its
critical points (the weakest point fails first); a point whose von Mises stress exceeds R_m
fails statically (lifetime 0).

Several load cases (task['cases']): each case's run is analysed as above, then the cases are mixed
point by point with their duty shares (flexrobot_fatigue.duty_cycle, Palmgren-Miner over the
operating time): 1/L_p = sum_i s_i D_i,p / t_i, L = min_p L_p -- the number
`flexrobot fatigue --case runs/cNN/a.mcap:s_a --case runs/cNN/b.mcap:s_b` prints.
"""

import math
import os
import time
import traceback
from pathlib import Path

import numpy as np

from flexrobot_fatigue.duty_cycle import damage_rate_per_s, mixed_lifetime
from flexrobot_fatigue.material import get_material
from flexrobot_fatigue.replay import read_stress_series
from flexrobot_fatigue.series_analysis import analyse
from flexrobot_sim.study.evaluate import CaseError, error_status


def fatigue_task(task: dict) -> dict:
    """Analyse every critical point of one candidate's run.

    task: c, out_dir, mcap (relative), point_materials, angles_deg (start, stop, step),
    haigh, miner. Returns: c, status, lifetime_s (inf when no damage), critical_point,
    utilisation (largest sigma_a / sigma_D,a* of a cycle at that point), points (per-point dicts
    with the static check: sigma_v_max_pa, static ok | yields | fails, and the run's periodic and
    transient_change: damage per cycle, last vs previous cycle), periodic, t_cycle_s,
    transient_change, wall_s.
    Several load cases: task['cases'] = [{name, share, mcap}]; each point's lifetime is the duty-cycle
    mix, its dict also holds damage_rate_per_s and 'cases' (per case: name, share, damage, t_task_s,
    lifetime_s alone, ...).
    """
    t0 = time.perf_counter()
    row = dict(c=task["c"], status="ok", lifetime_s=None, critical_point=None, points=[])
    try:
        if task.get("cases"):
            points, meta = _mixed_points(task)
        else:
            points, meta = _run_points(task, task["mcap"])
        row.update(meta)
        if not points:
            raise ValueError("the run has no critical points")
        # shortest life; among undamaged points the one closest to the endurance limit
        worst = min(points, key=lambda p: (p["lifetime_s"], -(p["damage_rate_per_s"] if "damage_rate_per_s" in p else p["damage"]),
                                           -p["utilisation"] if math.isfinite(p["utilisation"]) else math.inf))
        if math.isnan(worst["lifetime_s"]):
            raise FloatingPointError(f"NaN lifetime at {worst['name']}")
        row.update(lifetime_s=worst["lifetime_s"], critical_point=worst["name"], utilisation=worst["utilisation"],
                   points=points)
    except Exception as exc:
        row["status"] = error_status(exc)
        if os.environ.get("FLEXROBOT_STUDY_TRACEBACK"):
            traceback.print_exc()
    row["wall_s"] = time.perf_counter() - t0
    return row


_STATIC_ORDER = ("ok", "yields", "fails")


def _mixed_points(task: dict) -> tuple[list[dict], dict]:
    """Every case's points, mixed by name with the cases' shares (duty_cycle.mixed_lifetime)."""
    runs = []
    for case in task["cases"]:
        try:
            runs.append((case, *_run_points(task, case["mcap"])))
        except Exception as exc:
            raise CaseError(case["name"], exc) from exc
    names = [p["name"] for p in runs[0][1]]
    points = []
    for name in names:
        per = []
        for case, pts, _ in runs:
            found = next((p for p in pts if p["name"] == name), None)
            if found is None:
                raise ValueError(f"load case {case['name']}: its run has no point {name!r}")
            per.append((case, found))
        shares = [case["share"] for case, _ in per]
        lifetimes = [p["lifetime_s"] for _, p in per]
        utilisation = [p["utilisation"] for _, p in per if math.isfinite(p["utilisation"])]
        static = [p["static"] for _, p in per]
        changes = [p["transient_change"] for _, p in per if p.get("transient_change") is not None]
        points.append(dict(
            name=name, material=per[0][1]["material"], lifetime_s=mixed_lifetime(shares, lifetimes),
            damage_rate_per_s=damage_rate_per_s(shares, lifetimes),
            utilisation=max(utilisation) if utilisation else math.nan,
            sigma_v_max_pa=max(p["sigma_v_max_pa"] for _, p in per),
            static=max(static, key=lambda v: _STATIC_ORDER.index(v) if v in _STATIC_ORDER else 0),
            periodic=all(p["periodic"] for _, p in per), transient_change=max(changes) if changes else None,
            cases=[dict(name=case["name"], share=case["share"], **{k: p[k] for k in (
                "damage", "t_task_s", "lifetime_s", "cycles", "critical_angle_deg", "utilisation", "sigma_v_max_pa",
                "static")}) for case, p in per]))
    meta = dict(periodic=all(m["periodic"] for _, _, m in runs), t_cycle_s=None,
                transient_change=max((m["transient_change"] for _, _, m in runs if m["transient_change"] is not None),
                                     default=None))
    return points, meta


def _run_points(task: dict, mcap: str) -> tuple[list[dict], dict]:
    """The per-point results of one run (out_dir/mcap) and its periodic, t_cycle_s, transient_change."""
    series = read_stress_series(str(Path(task["out_dir"]) / mcap))
    materials = {**(task.get("point_materials") or {}), **(series.point_materials or {})}
    start, stop, step = task["angles_deg"]
    angles = np.arange(start, stop, step, dtype=float)
    cache = {}
    for name in series.point_names:
        if name not in materials:
            raise KeyError(f"critical point {name!r} has no material in the run")
        if materials[name] not in cache:
            cache[materials[name]] = get_material(materials[name])
    analysis = analyse(series, {p: cache[materials[p]] for p in series.point_names},
                       periodic=series.cycle_end_s is not None, angles_deg=angles, haigh=task["haigh"],
                       miner=task["miner"])
    points = []
    for pr in analysis.points:
        res = pr.result
        points.append(dict(name=pr.point, material=pr.material, damage=float(res.damage),
                           critical_angle_deg=float(res.critical_angle_deg), cycles=float(res.cycles),
                           t_task_s=float(res.t_task_s), lifetime_s=float(res.lifetime_s),
                           utilisation=float(getattr(res, "utilisation", math.nan)),
                           sigma_v_max_pa=pr.static.sigma_v_max_pa, static=pr.static.verdict,
                           periodic=analysis.periodic, transient_change=analysis.transient_change))
    return points, dict(periodic=analysis.periodic, t_cycle_s=analysis.t_cycle_s,
                        transient_change=analysis.transient_change)
