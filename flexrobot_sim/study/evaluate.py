"""One configuration of Algorithm 1: simulate it, compute its criteria, save its run.

Runs in a worker process (local pool or Dask worker): takes and returns plain dicts, never
raises for a failing configuration (the error becomes its status, the study goes on).

A configuration of a study of several load cases runs each case (task['cases']) into
runs/cNN/<case>.mcap; its J_osc and every other run criterion is the maximum over the cases (the
worst case rates the design), each case's values are kept in row['cases'].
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


class CaseError(Exception):
    """The error `exc` of load case `case` (error_status names the case after the error's type)."""

    def __init__(self, case: str, exc: BaseException):
        super().__init__(f"load case {case}: {exc}")
        self.case, self.exc = case, exc


def error_status(exc: BaseException) -> str:
    """'error: <Type>: <message>' on one line (the results.csv status of a failed configuration)."""
    cause = exc.exc if isinstance(exc, CaseError) else exc      # a case's error is named by its own type
    msg = " ".join(str(exc).split()) or "(no message)"
    name = "UserError" if isinstance(cause, UserError) else type(cause).__name__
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
    Several load cases: task['cases'] = [{name, share, overrides (on top of task['overrides']),
    mcap}], task['mcap'] their directory; the row's J_osc_m, t_task_s and criteria are the maxima
    over the cases, row['cases'] = [{name, share, mcap, J_osc_m, t_task_s, criteria}].
    """
    t0 = time.perf_counter()
    row = dict(c=task["c"], params=task["params"], status="ok", mass_kg=None, J_osc_m=None,
               t_task_s=None, mcap=None, point_materials={}, criteria={})
    try:
        if task.get("cases"):
            row.update(_evaluate_cases(task))
        else:
            row.update(_evaluate_run(task, task["overrides"], task["mcap"]))
    except Exception as exc:   # a failing configuration is a result, not the end of the study
        row["status"] = error_status(exc)
        if os.environ.get("FLEXROBOT_STUDY_TRACEBACK"):
            traceback.print_exc()
    row["wall_s"] = time.perf_counter() - t0
    return row


def _evaluate_cases(task: dict) -> dict:
    """Every load case of the configuration, then the maxima over the cases."""
    cases = []
    for case in task["cases"]:
        try:
            run = _evaluate_run(task, {**task["overrides"], **case["overrides"]}, case["mcap"])
        except Exception as exc:
            raise CaseError(case["name"], exc) from exc
        cases.append(dict(name=case["name"], share=case["share"], **run))
    masses = {c["mass_kg"] for c in cases}
    if len(masses) != 1:        # the design is the same in every case; its mass must be too
        raise ValueError(f"the load cases give different moved masses {sorted(masses)} kg")
    columns = list(cases[0]["criteria"])
    return dict(mass_kg=cases[0]["mass_kg"], J_osc_m=max(c["J_osc_m"] for c in cases),
                t_task_s=max(c["t_task_s"] for c in cases), mcap=task["mcap"],
                point_materials={k: v for c in cases for k, v in c["point_materials"].items()},
                criteria={col: max(c["criteria"][col] for c in cases) for col in columns},
                cases=[{k: c[k] for k in ("name", "share", "mcap", "J_osc_m", "t_task_s", "criteria")}
                       for c in cases])


def _evaluate_run(task: dict, overrides: dict, mcap: str) -> dict:
    """Simulate one load case of the configuration and save its run as out_dir/mcap."""
    robot = load_robot(task["robot_path"], overrides)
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
    path = Path(task["out_dir"]) / mcap
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
    write_run_mcap(str(tmp), result)
    os.replace(tmp, path)     # a killed run never leaves a half-written cNN.mcap
    return dict(mass_kg=mass, J_osc_m=josc, t_task_s=float(result.t_task_s), mcap=mcap,
                point_materials=dict(result.point_materials), criteria=crit)


def reference_mass(robot_path: str | None, overrides: dict) -> float:
    """Moved mass m_0 of the initial configuration (the denominator of J_m), without simulating."""
    robot = load_robot(robot_path, overrides)
    mass = float(robot.mass_kg)
    if not (math.isfinite(mass) and mass > 0):
        raise UserError(f"reference configuration has moved mass {mass} kg")
    return mass

