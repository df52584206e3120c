"""The study's load case: planned once for the reference configuration, used by every configuration.

Paper sec. 3.3: the representative trajectory is computed for the initial (reference) configuration
and then applied to all configurations.  A double-S or file load case does not depend on the
configuration; a time-optimal one does (its torque limit acts through the robot's inertia).  So a
study whose reference robot has `trajectory.kind: time_optimal` plans it once, stores it as
DIR/trajectory.csv (t, q, dq, ddq at the simulation step rate) and gives every configuration
`trajectory: {kind: file, path: DIR/trajectory.csv}`; `--resume` reads the stored file again
instead of planning anew.  When an axis of the study varies a trajectory key, each configuration
plans its own load case (that axis is then a parameter of the task, not of the design).

Several load cases (StudySpec.load_cases, two or more): the same rule per case, a time-optimal
case stored as DIR/trajectory_<case>.csv; reference_load_cases gives each case's overrides.  A
study of one load case (a `load_cases:` list of one) is a single-case study: DIR/trajectory.csv.
"""

from __future__ import annotations

import copy
from pathlib import Path

from flexrobot_common.output_file import atomic_output
from flexrobot_common.paths import config_file
from flexrobot_common.yaml_file import read_yaml
from flexrobot_sim.load_case import FILE, TIME_OPTIMAL, LoadCase, case_overrides, trajectory_kind
from flexrobot_sim.robot import DEFAULT_ROBOT, apply_override, key_under, load_robot
from flexrobot_sim.trajectory_file import sample_cycle, write_trajectory_csv

TRAJECTORY_FILE = "trajectory.csv"


def reference_trajectory(spec, out_dir, *, resume: bool) -> dict:
    """Overrides for every configuration ({} when the load case needs no sharing), after writing
    (or, resumed, reusing) DIR/trajectory.csv."""
    if len(spec.load_cases) == 1:
        return _case_overrides(spec, spec.load_cases[0], Path(out_dir) / TRAJECTORY_FILE, resume=resume)
    if any(key_under(k, "trajectory") for k in spec.keys):
        return {}
    if _reference_kind(spec) != TIME_OPTIMAL:
        return {}
    robot = load_robot(str(spec.robot_path) if spec.robot_path else None, spec.reference_overrides())
    path = Path(out_dir) / TRAJECTORY_FILE
    if not (resume and path.is_file()):
        rate_hz = float(spec.rate_hz or robot.sim.rate_hz) * robot.sim.substeps
        with atomic_output(path) as tmp:
            write_trajectory_csv(tmp, *sample_cycle(robot.trajectory(cycles=1), rate_hz))
    return {"trajectory": {"kind": FILE, "path": str(path.resolve()),
                           "cycles": int(robot.trajectory_spec.get("cycles", 1))}}


def case_trajectory_file(name: str) -> str:
    """The stored reference trajectory of load case `name` in a study of several cases."""
    return f"trajectory_{name}.csv"


def reference_load_cases(spec, out_dir, *, resume: bool) -> list[tuple[LoadCase, dict]]:
    """(case, robot overrides of that case for every configuration) of each of spec.load_cases, a
    time-optimal case planned for the reference configuration into DIR/trajectory_<case>.csv (or,
    resumed, that file reused)."""
    return [(case, _case_overrides(spec, case, Path(out_dir) / case_trajectory_file(case.name), resume=resume))
            for case in spec.load_cases]


def _case_overrides(spec, case: LoadCase, path: Path, *, resume: bool) -> dict:
    over = case_overrides(case)
    if trajectory_kind(case.trajectory) != TIME_OPTIMAL:
        return over             # the same for every configuration as it is
    robot = load_robot(str(spec.robot_path) if spec.robot_path else None, {**spec.reference_overrides(), **over})
    if not (resume and path.is_file()):
        rate_hz = float(spec.rate_hz or robot.sim.rate_hz) * robot.sim.substeps
        with atomic_output(path) as tmp:
            write_trajectory_csv(tmp, *sample_cycle(robot.trajectory(cycles=1), rate_hz))
    over["trajectory"] = {"kind": FILE, "path": str(path.resolve()),
                          "cycles": int(case.trajectory.get("cycles", 1))}
    return over


def _reference_kind(spec) -> str | None:
    """The reference configuration's trajectory.kind, from the robot file and the study's
    trajectory overrides only (deciding it must not build, or fail on, the whole robot)."""
    raw = read_yaml(spec.robot_path if spec.robot_path else config_file(DEFAULT_ROBOT), "robot")
    if not isinstance(raw, dict):
        return None
    raw = {"trajectory": copy.deepcopy(raw.get("trajectory"))}
    for key, value in spec.reference_overrides().items():
        if key_under(key, "trajectory"):
            apply_override(raw, key, value)
    traj = raw["trajectory"]
    return trajectory_kind(traj) if isinstance(traj, dict) else None


__all__ = ["TRAJECTORY_FILE", "case_trajectory_file", "reference_load_cases", "reference_trajectory"]
