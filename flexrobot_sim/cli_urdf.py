"""`flexrobot urdf export` and `flexrobot urdf import`: our robot file <-> URDF (flexrobot_sim.urdf).

    flexrobot urdf export [--robot FILE] [--set KEY=VALUE ...] [--no-extension] -o robot.urdf
    flexrobot urdf import robot.urdf --elastic LINK=profile:sizes[:material] ... [--gear-stiffness [JOINT=]N_M_RAD ...]
                          [--kp [JOINT=]VALUE ...] [--set KEY=VALUE ...] [--no-extension] -o robot.yaml

Both validate everything before writing, write the output whole or not at all (temporary file +
rename) and never replace an input.  Defaults of a plain import: urdf.JOINT_DEFAULTS, the shipped
robot's control and simulation sections and a placeholder load case (README "URDF").
"""

from __future__ import annotations

import argparse
from pathlib import Path

from flexrobot_common.errors import UserError
from flexrobot_common.output_file import atomic_output, check_output
from flexrobot_common.paths import config_file
from flexrobot_common.user_file import read_user_text
from flexrobot_common.yaml_file import dump_yaml

from .cli_sim import add_robot_arguments
from .robot import DEFAULT_ROBOT, apply_override, load_robot, parse_override, parse_robot
from .urdf import JOINT_DEFAULTS, export_urdf, import_urdf, parse_elastic, parse_joint_value, parse_urdf

# the per-joint options of `urdf import`: option -> (robot file key, what it is)
JOINT_OPTIONS = {
    "gear_ratio": ("ratio", "gear ratio i_G"),
    "gear_stiffness": ("stiffness", "gear stiffness c, N m/rad"),
    "gear_damping": ("damping", "gear damping d, N m s/rad"),
    "rotor_inertia": ("rotor_inertia", "rotor inertia J_M on the motor shaft, kg m^2"),
    "torque_max": ("torque_max", "torque limit (output side), N m (default: the URDF joint's effort, else"),
    "kp": ("kp", "PD gain kp, N m/rad"),
    "kd": ("kd", "PD gain kd, N m s/rad"),
}


def register(subparsers) -> None:
    p = subparsers.add_parser("urdf", help="export a robot as URDF, or build a robot file from a URDF",
                              description="URDF in and out: the rigid kinematic chain of a robot file as URDF, "
                              "and a robot file from a URDF plus the sections of its elastic links.")
    sub = p.add_subparsers(dest="urdf_command", metavar="{export,import}")
    sub.required = True
    e = sub.add_parser("export", help="write the robot's rigid chain as URDF",
                       description="Write the robot's rigid kinematic chain as URDF: joints (origins, axes, "
                       "limits), link inertials of the housings and the tubes, simple visuals, and what URDF "
                       "cannot carry in a <flexrobot:extension> element that URDF parsers ignore.")
    add_robot_arguments(e)
    e.add_argument("-o", "--output", required=True, metavar="ROBOT.urdf", help="URDF file to write (.urdf)")
    e.add_argument("--no-extension", action="store_true",
                   help="leave out the <flexrobot:extension> element (a plain URDF)")
    e.set_defaults(func=run_export)

    i = sub.add_parser("import", help="build a robot file from a URDF and the elastic links' sections",
                       description="Build a robot YAML from a serial-chain URDF: revolute joints, fixed "
                       "frames lumped into their bodies, the payload after the last joint, the end-effector "
                       "at the leaf frame. Name every elastic link with its section (--elastic); a URDF "
                       "written by `flexrobot urdf export` carries its sections, gears and load case itself.",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog="defaults of a plain URDF: " + ", ".join(f"{k} {v:g}" for k, v in JOINT_DEFAULTS.items())
                       + "; material EN AW-6082 T6; control and simulation of the shipped robot; a placeholder "
                       "load case (every joint from 0 by +0.5 rad; set trajectory.* with --set)\n")
    i.add_argument("urdf", metavar="ROBOT.urdf", help="URDF file")
    i.add_argument("--elastic", action="append", default=[], metavar="LINK=PROFILE:SIZES[:MATERIAL]",
                   help="an elastic URDF link and its tube, sizes in m: hollow_square:a:t, hollow_rectangle:b:h:t, "
                   "hollow_circle:d:t (e.g. link1=hollow_square:0.035:0.004:EN AW-6082 T6); repeat per link")
    for opt, (key, what) in JOINT_OPTIONS.items():
        default = f"{JOINT_DEFAULTS[key]:g})" if what.endswith("else") else f"(default {JOINT_DEFAULTS[key]:g})"
        i.add_argument(f"--{opt.replace('_', '-')}", dest=opt, action="append", default=[], metavar="[JOINT=]VALUE",
                       help=f"{what} {default}; JOINT=VALUE sets one joint, VALUE every joint")
    i.add_argument("--materials", metavar="FILE", help="materials file (default: the shipped config/materials.yaml)")
    i.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="set a value of the built robot file by dotted key, lists 1-based (e.g. trajectory.cycles=3)")
    i.add_argument("--no-extension", action="store_true",
                   help="ignore a <flexrobot:extension> element: take the URDF and the options alone")
    i.add_argument("-o", "--output", required=True, metavar="ROBOT.yaml", help="robot file to write (.yaml)")
    i.set_defaults(func=run_import)


def _write_text(path: Path, text: str) -> None:
    with atomic_output(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")


def run_export(args) -> int:

    robot_file = Path(args.robot) if args.robot is not None else config_file(DEFAULT_ROBOT)
    out = check_output(args.output, "-o", inputs=[robot_file], suffix=".urdf")
    robot = load_robot(args.robot, args.overrides)
    text = export_urdf(robot, base_dir=robot_file.parent, extension=not args.no_extension)
    _write_text(out, text)
    print(f"wrote {out} ({len(robot.joints)} joints, {len(robot.links)} elastic links as rigid tubes"
          f"{'' if args.no_extension else ', flexrobot extension'})")
    return 0


def _joint_options(args) -> dict:
    options: dict = {}
    for opt, (key, _what) in JOINT_OPTIONS.items():
        for text in getattr(args, opt):
            joint, value = parse_joint_value(text, f"--{opt.replace('_', '-')}")
            options.setdefault(joint, {})[key] = value
    return options


def run_import(args) -> int:
    if Path(args.output).suffix.lower() not in (".yaml", ".yml"):
        raise UserError(f"-o {args.output!r} must end in .yaml or .yml")
    out = check_output(args.output, "-o", inputs=[args.urdf, args.materials])
    elastic = [parse_elastic(text) for text in args.elastic]
    seen = [e.link for e in elastic]
    if len(set(seen)) != len(seen):
        raise UserError(f"--elastic names link {next(n for n in seen if seen.count(n) > 1)!r} twice")
    overrides = [parse_override(text) for text in args.overrides]
    materials = args.materials
    for key, value in overrides:       # the tubes' densities come from the materials file too
        if key == "materials_file" and isinstance(value, str):
            materials = value
    materials = str(Path(materials).resolve()) if materials else None     # (the output may be elsewhere)
    chain = parse_urdf(read_user_text(args.urdf, "URDF"), args.urdf)
    spec = import_urdf(chain, elastic, joint_options=_joint_options(args), materials_file=materials,
                       use_extension=not args.no_extension)
    for key, value in overrides:
        apply_override(spec, key, materials if key == "materials_file" and isinstance(value, str) else value)
    robot = parse_robot(spec, base_dir=out.parent)        # validated before anything is written
    text = (f"# flexrobot robot file imported from {Path(args.urdf).name} by `flexrobot urdf import` "
            f"(README \"URDF\"); SI units\n" + dump_yaml(spec, sort_keys=False, default_flow_style=None))
    _write_text(out, text)
    print(f"wrote {out}: {len(robot.joints)} joints ({', '.join(robot.joint_names)}), {len(robot.links)} elastic "
          f"links, moved mass {robot.mass_kg:.3f} kg")
    return 0
