"""The study's load case: planned once for the reference configuration, used by every configuration.

Paper sec. 3.3: the representative trajectory is computed for the initial (reference) configuration
and then applied to all configurations.  A double-S or file load case does not depend on the
configuration; a time-optimal one does (its torque limit acts through the robot's inertia).  So a
study whose reference robot has `trajectory.kind: time_optimal` plans it once, stores it as
DIR/trajectory.csv (t, q, dq, ddq at the simulation step rate) and gives every configuration
`trajectory: {kind: file, path: DIR/trajectory.csv}`; `--resume` reads the stored file again
instead of planning anew.  When an axis of the study varies a trajectory key, each configuration
plans its own load case (that axis is then a parameter of the task, not of the design).
"""

from __future__ import annotations

import copy
from pathlib import Path

from flexrobot_common.output_file import atomic_output
from flexrobot_common.paths import config_file
from flexrobot_common.yaml_file import read_yaml
from flexrobot_sim.load_case import FILE, TIME_OPTIMAL, trajectory_kind
from flexrobot_sim.robot import DEFAULT_ROBOT, apply_override, load_robot
from flexrobot_sim.trajectory_file import sample_cycle, write_trajectory_csv

TRAJECTORY_FILE = "trajectory.csv"


def reference_trajectory(spec, out_dir, *, resume: bool) -> dict:
    """Overrides for every configuration ({} when the load case needs no sharing), after writing
    (or, resumed, reusing) DIR/trajectory.csv."""
    if any(k == "trajectory" or k.startswith("trajectory.") for k in spec.keys):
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


def _reference_kind(spec) -> str | None:
    """The reference configuration's trajectory.kind, from the robot file and the study's
    trajectory overrides only (deciding it must not build, or fail on, the whole robot)."""
    raw = read_yaml(spec.robot_path if spec.robot_path else config_file(DEFAULT_ROBOT), "robot")
    if not isinstance(raw, dict):
        return None
    raw = {"trajectory": copy.deepcopy(raw.get("trajectory"))}
    for key, value in spec.reference_overrides().items():
        if key == "trajectory" or key.startswith("trajectory."):
            apply_override(raw, key, value)
    traj = raw["trajectory"]
    return trajectory_kind(traj) if isinstance(traj, dict) else None


__all__ = ["TRAJECTORY_FILE", "reference_trajectory"]
