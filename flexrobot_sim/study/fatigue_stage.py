"""Lifetime of a candidate design (paper section 5.2): Algorithm 2 at each critical point.

The stresses are read back from the candidate's saved run (DIR/runs/cNN.mcap), so the
fatigue stage needs nothing but the study directory. The lifetime of a configuration is the
minimum over its critical points (the weakest point fails first).
"""

import math
import os
import time
from pathlib import Path

from flexrobot_sim.study.evaluate import error_status


def fatigue_task(task: dict) -> dict:
    """Analyse every critical point of one candidate's run.

    task: c, out_dir, mcap (relative), point_materials, angles_deg (start, stop, step),
    haigh, miner. Returns: c, status, lifetime_s (inf when no damage), critical_point,
    utilisation (largest sigma_a / sigma_D,a* of a cycle at that point), points (per-point dicts), wall_s.
    """
    t0 = time.perf_counter()
    row = dict(c=task["c"], status="ok", lifetime_s=None, critical_point=None, points=[])
    try:
        import numpy as np

        from flexrobot_fatigue.lifetime import analyse_point
        from flexrobot_fatigue.material import get_material
        from flexrobot_fatigue.replay import read_stress_series

        series = read_stress_series(str(Path(task["out_dir"]) / task["mcap"]))
        materials = {**(task.get("point_materials") or {}), **(series.point_materials or {})}
        start, stop, step = task["angles_deg"]
        angles = np.arange(start, stop, step, dtype=float)
        cache = {}
        points = []
        for j, name in enumerate(series.point_names):
            if name not in materials:
                raise KeyError(f"critical point {name!r} has no material in the run")
            mat_name = materials[name]
            if mat_name not in cache:
                cache[mat_name] = get_material(mat_name)
            res = analyse_point(series.t_s, series.sigma_pa[:, j], series.tau_pa[:, j], cache[mat_name],
                                name=name, angles_deg=angles, haigh=task["haigh"], miner=task["miner"])
            points.append(dict(name=name, material=mat_name, damage=float(res.damage),
                               critical_angle_deg=float(res.critical_angle_deg), cycles=float(res.cycles),
                               t_task_s=float(res.t_task_s), lifetime_s=float(res.lifetime_s),
                               utilisation=float(getattr(res, "utilisation", math.nan))))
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
            import traceback

            traceback.print_exc()
    row["wall_s"] = time.perf_counter() - t0
    return row
