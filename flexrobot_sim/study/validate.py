"""Check a study against the robot before anything runs: every study parameter must be a key
of the robot description, and every load case of the study must fit the reference robot (one
clear UserError naming it otherwise)."""

from flexrobot_common.errors import UserError
from flexrobot_sim.load_case import case_overrides
from flexrobot_sim.robot import load_robot
from flexrobot_sim.study.spec import StudySpec


def validate_spec(spec: StudySpec) -> None:
    robot = str(spec.robot_path) if spec.robot_path else None
    ref = spec.reference_overrides()
    try:
        load_robot(robot, ref)
    except UserError as exc:
        raise UserError(f"study reference configuration: {exc}") from None
    for case in spec.load_cases:
        try:
            load_robot(robot, {**ref, **case_overrides(case)})
        except UserError as exc:
            raise UserError(f"study load case {case.name!r}: {exc}") from None
    for axis in spec.axes:
        try:
            load_robot(robot, {**ref, axis.key: axis.values[0]})
        except UserError as exc:
            raise UserError(f"study parameter {axis.key!r}: {exc}") from None
