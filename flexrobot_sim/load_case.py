"""The load case of a robot file's `trajectory:` mapping, by its `kind` (paper sec. 3.3):

- ``double_s`` (default): the synchronised jerk-limited pick-and-place (flexrobot_sim.trajectory),
- ``time_optimal``: the same path, minimum time under velocity, acceleration and motor torque limits
  (flexrobot_sim.time_optimal),
- ``file``: a user's own joint motion from a CSV or an MCAP recording (flexrobot_sim.trajectory_file).

Every kind returns an object with the interface of trajectory.Trajectory: waypoints_rad (the first
row is the start pose), cycles, t_cycle_s, t_task_s, cycle_end_s, sample(t), jerk(t), peaks().

Several load cases with duty shares (issue 13, paper sec. 3.3 "one or several trajectories"):
``load_cases:`` in the robot or the study file, a list of ``{name, trajectory, share}``: the
robot spends the share s_i of its operating time on case i (flexrobot_fatigue.duty_cycle).
parse_load_cases validates the list; case_overrides turns one case into the robot overrides that
make it the robot's only load case.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass
from pathlib import Path

from flexrobot_common.errors import UserError
from flexrobot_fatigue.duty_cycle import CaseShare, check_shares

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


# a case name is a file name (runs/cNN/<name>.mcap, trajectory_<name>.csv) and a results.csv column
# suffix: letters, digits, '_' and '-', starting with a letter or digit
CASE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
_CASE_KEYS = {"name", "trajectory", "share"}


@dataclass(frozen=True)
class LoadCase:
    """One load case of a duty cycle: its name, its share of the operating time (0 < share <= 1,
    the shares of all cases sum to 1) and its trajectory mapping (any kind)."""

    name: str
    share: float
    trajectory: dict

    def to_dict(self) -> dict:
        return {"name": self.name, "share": self.share, "trajectory": copy.deepcopy(self.trajectory)}


def parse_load_cases(raw, where: str = "load_cases", base_dir: Path | None = None) -> tuple[LoadCase, ...]:
    """The validated `load_cases:` list; UserError (one line, naming the entry) for a list that is
    empty, an entry that is no {name, trajectory, share} mapping, an unsafe or repeated name, a share
    that is not a number in (0, 1], shares not summing to 1 (within duty_cycle.SHARE_SUM_TOL = 1e-9)
    or an unknown trajectory kind.  A file trajectory's relative path is taken relative to base_dir."""
    if not isinstance(raw, list) or not raw:
        raise UserError(f"{where} must be a non-empty list of {{name, trajectory, share}} mappings")
    cases = []
    for i, entry in enumerate(raw, start=1):
        here = f"{where}.{i}"
        if not isinstance(entry, dict):
            raise UserError(f"{here} must be a mapping with name, trajectory and share")
        extra = sorted(set(entry) - _CASE_KEYS, key=str)
        missing = sorted(_CASE_KEYS - set(entry))
        if extra or missing:
            what = f"unknown key {extra[0]!r}" if extra else f"missing {missing[0]!r}"
            raise UserError(f"{here}: {what} (a load case has exactly: name, trajectory, share)")
        name = entry["name"]
        if not isinstance(name, str) or not CASE_NAME.fullmatch(name):
            raise UserError(f"{here}.name = {name!r} is not a safe case name (1 to 64 letters, digits, '_' or "
                            f"'-', starting with a letter or digit: it names files and results columns)")
        here = f"{where}.{i} ({name})"
        share = entry["share"]
        if isinstance(share, bool) or not isinstance(share, int | float) or not math.isfinite(share) \
                or not 0.0 < share <= 1.0:
            raise UserError(f"{here}: share = {share!r} must be a number in (0, 1] (the case's fraction of "
                            f"the operating time)")
        traj = copy.deepcopy(entry["trajectory"])
        trajectory_kind(traj, f"{here}.trajectory")
        if traj.get("kind") == FILE and isinstance(traj.get("path"), str) and base_dir is not None \
                and not Path(traj["path"]).is_absolute():
            traj["path"] = str(Path(base_dir) / traj["path"])
        cases.append(LoadCase(name, float(share), traj))
    check_shares([CaseShare(c.name, c.share) for c in cases], where)
    return tuple(cases)


def case_overrides(case: LoadCase) -> dict:
    """Robot overrides that make `case` the robot's one load case (its trajectory, no load_cases)."""
    return {"load_cases": None, "trajectory": copy.deepcopy(case.trajectory)}


def select_case(cases, name: str, where: str = "--case") -> LoadCase:
    """The case called `name`; UserError naming the known ones otherwise."""
    for case in cases:
        if case.name == name:
            return case
    if not cases:
        raise UserError(f"{where} {name}: the robot has no load_cases (it has one trajectory)")
    raise UserError(f"{where} {name!r}: no such load case (known: {', '.join(c.name for c in cases)})")


__all__ = ["CASE_NAME", "FILE", "KINDS", "TIME_OPTIMAL", "LoadCase", "case_overrides", "parse_load_cases",
           "plan_trajectory", "select_case", "trajectory_kind"]
