"""One configuration of Algorithm 1: simulate it, compute its criteria, save its run.

Runs in a worker process (local pool or Dask worker): takes and returns plain dicts, never
raises for a failing configuration (the error becomes its status, the study goes on).
"""

import math
import os
import time
import traceback
from pathlib import Path

from flexrobot_common.errors import UserError
from flexrobot_sim.bag import write_run_mcap
from flexrobot_sim.criteria import DEFAULT_SETTLE_TOL_M
from flexrobot_sim.robot import load_robot
from flexrobot_sim.simulate import simulate
from flexrobot_sim.study.spec import DEFAULT_WARMUP_CYCLES


def run_name(c: int, total: int) -> str:
    """Run file name of configuration c: c01.mcap ... (at least two digits, wider for big grids)."""
    return f"c{c:0{max(2, len(str(total)))}d}.mcap"


def error_status(exc: BaseException) -> str:
    """'error: <Type>: <message>' on one line (the results.csv status of a failed configuration)."""
    msg = " ".join(str(exc).split()) or "(no message)"
    name = "UserError" if isinstance(exc, UserError) else type(exc).__name__
    return f"error: {name}: {msg}"


def evaluate(task: dict) -> dict:
    """Simulate configuration task['c'] and return its row.

    task: c, params (dotted key -> SI value), overrides (all robot overrides), robot_path
    (str or None), out_dir, mcap (path relative to out_dir), cycles, rate_hz, warmup_cycles
    (default spec.DEFAULT_WARMUP_CYCLES). The run holds warmup_cycles + cycles task cycles: the
    fatigue stage analyses the last one as the periodic steady state, J_osc is over the whole run.
    settle_tol_m (default criteria.DEFAULT_SETTLE_TOL_M): the settling band of t_settle.
    Returns: c, params, status ('ok' or 'error: ...'), mass_kg, J_osc_m, t_task_s, mcap,
    point_materials, criteria ({results column: SI value} of criteria.RUN_CRITERIA), wall_s.
    """
    t0 = time.perf_counter()
    row = dict(c=task["c"], params=task["params"], status="ok", mass_kg=None, J_osc_m=None,
               t_task_s=None, mcap=None, point_materials={}, criteria={})
    try:
        robot = load_robot(task["robot_path"], task["overrides"])
        cycles = task.get("cycles") or int(robot.trajectory_spec.get("cycles", 1))
        warmup = task.get("warmup_cycles")
        cycles = int(cycles) + int(DEFAULT_WARMUP_CYCLES if warmup is None else warmup)
        rate_hz = task.get("rate_hz") or float(robot.sim.rate_hz)
        result = simulate(robot, cycles=int(cycles), rate_hz=float(rate_hz),
                          settle_tol_m=float(task.get("settle_tol_m") or DEFAULT_SETTLE_TOL_M))
        mass, josc = float(result.mass_kg), float(result.J_osc_m)
        crit = result.criteria.columns()
        bad = {k: v for k, v in {"mass_kg": mass, "J_osc_m": josc, **crit}.items() if not math.isfinite(v)}
        if bad:
            raise FloatingPointError(f"non-finite criteria: {', '.join(f'{k} = {v}' for k, v in bad.items())}")
        path = Path(task["out_dir"]) / task["mcap"]
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
        write_run_mcap(str(tmp), result)
        os.replace(tmp, path)     # a killed run never leaves a half-written cNN.mcap
        row.update(mass_kg=mass, J_osc_m=josc, t_task_s=float(result.t_task_s), mcap=task["mcap"],
                   point_materials=dict(result.point_materials), criteria=crit)
    except Exception as exc:   # a failing configuration is a result, not the end of the study
        row["status"] = error_status(exc)
        if os.environ.get("FLEXROBOT_STUDY_TRACEBACK"):
            traceback.print_exc()
    row["wall_s"] = time.perf_counter() - t0
    return row


def reference_mass(robot_path: str | None, overrides: dict) -> float:
    """Moved mass m_0 of the initial configuration (the denominator of J_m), without simulating."""
    robot = load_robot(robot_path, overrides)
    mass = float(robot.mass_kg)
    if not (math.isfinite(mass) and mass > 0):
        raise UserError(f"reference configuration has moved mass {mass} kg")
    return mass

