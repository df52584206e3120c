"""The load case of a robot file's `trajectory:` mapping, by its `kind` (paper sec. 3.3):

- ``double_s`` (default): the synchronised jerk-limited pick-and-place (flexrobot_sim.trajectory),
- ``time_optimal``: the same path, minimum time under velocity, acceleration and motor torque limits
  (flexrobot_sim.time_optimal),
- ``file``: a user's own joint motion from a CSV or an MCAP recording (flexrobot_sim.trajectory_file).

Every kind returns an object with the interface of trajectory.Trajectory: waypoints_rad (the first
row is the start pose), cycles, t_cycle_s, t_task_s, cycle_end_s, sample(t), jerk(t), peaks().
"""

from __future__ import annotations

from flexrobot_common.errors import UserError

from .time_optimal import plan_time_optimal
from .trajectory import KIND as DOUBLE_S
from .trajectory import plan_from_spec
from .trajectory_file import load_file_trajectory

TIME_OPTIMAL = "time_optimal"
FILE = "file"
KINDS = (DOUBLE_S, TIME_OPTIMAL, FILE)


def trajectory_kind(spec, where: str = "trajectory") -> str:
    """The kind of a trajectory mapping (default double_s); UserError for an unknown one."""
    if not isinstance(spec, dict):
        raise UserError(f"{where} must be a mapping (kind: {' | '.join(KINDS)}, ...)")
    kind = spec.get("kind", DOUBLE_S)
    if kind not in KINDS:
        raise UserError(f"{where}.kind = {kind!r} is not one of {', '.join(KINDS)}")
    return kind


def plan_trajectory(robot, spec: dict, *, cycles: int | None = None, where: str = "trajectory", model=None):
    """The planned (or read) load case of `spec` for `robot`; `cycles` overrides spec['cycles']."""
    kind = trajectory_kind(spec, where)
    if kind == TIME_OPTIMAL:
        return plan_time_optimal(robot, spec, cycles=cycles, where=where, model=model)
    if kind == FILE:
        return load_file_trajectory(robot, spec, cycles=cycles, where=where)
    return plan_from_spec(spec, cycles=cycles, where=where)


__all__ = ["FILE", "KINDS", "TIME_OPTIMAL", "plan_trajectory", "trajectory_kind"]
