"""Lifetime of a candidate design (paper section 5.2): Algorithm 2 at each critical point.

The stresses are read back from the candidate's saved run (DIR/runs/cNN.mcap), so the
fatigue stage needs nothing but the study directory. The run's last task cycle, after the
warm-up cycles, is analysed as the periodic steady state of the load case (damage per cycle,
lifetime = t_cycle / D_cycle; flexrobot_fatigue.series_analysis); a run that marks no task
cycle is counted as a whole history. The lifetime of a configuration is the minimum over its
critical points (the weakest point fails first); a point whose von Mises stress exceeds R_m
fails statically (lifetime 0).
"""

import math
import os
import time
import traceback
from pathlib import Path

import numpy as np

from flexrobot_fatigue.material import get_material
from flexrobot_fatigue.replay import read_stress_series
from flexrobot_fatigue.series_analysis import analyse
from flexrobot_sim.study.evaluate import error_status


def fatigue_task(task: dict) -> dict:
    """Analyse every critical point of one candidate's run.

    task: c, out_dir, mcap (relative), point_materials, angles_deg (start, stop, step),
    haigh, miner. Returns: c, status, lifetime_s (inf when no damage), critical_point,
    utilisation (largest sigma_a / sigma_D,a* of a cycle at that point), points (per-point dicts
    with the static check: sigma_v_max_pa, static ok | yields | fails, and the run's periodic and
    transient_change: damage per cycle, last vs previous cycle), periodic, t_cycle_s,
    transient_change, wall_s.
    """
    t0 = time.perf_counter()
    row = dict(c=task["c"], status="ok", lifetime_s=None, critical_point=None, points=[])
    try:
        series = read_stress_series(str(Path(task["out_dir"]) / task["mcap"]))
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
        row.update(periodic=analysis.periodic, t_cycle_s=analysis.t_cycle_s,
                   transient_change=analysis.transient_change)
        if not points:
            raise ValueError("the run has no critical points")
        # shortest life; among undamaged points the one closest to the endurance limit
        worst = min(points, key=lambda p: (p["lifetime_s"], -p["damage"],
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
