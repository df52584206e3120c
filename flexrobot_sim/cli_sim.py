"""`flexrobot simulate` and `flexrobot modes`: the load-case simulation and the linearised modes.

    flexrobot simulate [--robot FILE] [--set KEY=VALUE ...] [--case NAME] [-o run.mcap] [--json] [--cycles N]
                       [--rerun [ADDR]]
    flexrobot modes    [--robot FILE] [--set KEY=VALUE ...] [--pose q1,q2,...] [--json]

Dotted keys use 1-based list entries (links.1 = the first elastic link).  A robot file with
`load_cases:` simulates its first case, or the one --case names (one run per call: each case is
its own recording, mixed afterwards by `flexrobot fatigue --case A.mcap:s_A --case B.mcap:s_B`).
Heavy imports happen in run_*, so `flexrobot --help` stays quick.
"""

from __future__ import annotations

import json
import math
import sys
import time

from flexrobot_common.errors import UserError
from flexrobot_common.human import seconds_text
from flexrobot_common.output_file import check_output
from flexrobot_common.paths import config_file

from .bag import write_run_mcap
from .criteria import CRITERIA, DEFAULT_SETTLE_TOL_M, check_settle_tol
from .dynamics.modes import robot_modes
from .load_case import case_overrides, select_case
from .review.live import LiveLogger, add_rerun_argument
from .robot import DEFAULT_ROBOT, load_robot
from .run_checks import warn_saturation
from .simulate import concat_results, simulate, stream


def _checked_output(args):
    """The -o path once it is fit to write (ends in .mcap, is no input, its directory exists)."""
    if not args.output:
        return None

    robot_file = args.robot if args.robot is not None else config_file(DEFAULT_ROBOT)
    return check_output(args.output, "-o", inputs=[robot_file], suffix=".mcap")


def add_robot_arguments(parser) -> None:
    """--robot FILE and --set KEY=VALUE, as every command that loads a robot takes them."""
    parser.add_argument("--robot", metavar="FILE", help="robot YAML (default: the shipped config/robot.yaml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a robot value by dotted key, lists 1-based (e.g. links.1.section.t=0.003)")


def register(subparsers) -> None:
    p = subparsers.add_parser("simulate", help="simulate the representative load case of a robot",
                              description="Simulate the PD-controlled elastic robot on its representative "
                              "pick-and-place load case; print the moved mass, J_osc and peak root stresses.")
    add_robot_arguments(p)
    p.add_argument("-o", "--output", metavar="RUN.mcap",
                   help="write the run as rosbag2-compatible MCAP (must end in .mcap and not be an input)")
    p.add_argument("--json", action="store_true", help="print a JSON summary instead of text")
    p.add_argument("--case", metavar="NAME", default=None,
                   help="the load case to simulate of a robot file with load_cases: (default: the first)")
    p.add_argument("--cycles", type=int, default=None, metavar="N",
                   help="task cycles to simulate (default: trajectory.cycles of the robot file)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="output sample rate (default: simulation.rate_hz)")
    p.add_argument("--settle-tol", dest="settle_tol_m", type=float, default=None, metavar="M",
                   help="settling band of the settling-time criterion t_settle, in m (default 0.0005)")
    add_rerun_argument(p)
    p.set_defaults(func=run_simulate)

    m = subparsers.add_parser("modes", help="eigenfrequencies of the robot linearised at a pose",
                              description="Eigenfrequencies (Hz) and mode shapes of the robot linearised "
                              "about its static equilibrium at a pose, motors held (q_M fixed).")
    add_robot_arguments(m)
    m.add_argument("--pose", metavar="Q1,Q2,...", help="joint angles in rad (default: first waypoint)")
    m.add_argument("--json", action="store_true", help="print frequencies and mode shapes as JSON")
    m.add_argument("--count", type=int, default=10, metavar="N", help="modes to print in text mode (default 10)")
    m.set_defaults(func=run_modes)


def _simulate_live(robot, target: str, *, cycles: int, rate_hz: float, settle_tol_m: float):
    """simulate() in 0.1 s chunks, each streamed to the rerun viewer at `target` as it is computed."""
    live = LiveLogger(target, name=robot.name, robot=robot)
    chunks = []
    try:
        for chunk in stream(robot, chunk_s=0.1, cycles=cycles, rate_hz=rate_hz, kept=True,
                            settle_tol_m=settle_tol_m):
            live.log(chunk)
            chunks.append(chunk)
    except BaseException:
        try:
            live.close()            # flush what was streamed; the simulation's error is the one to report
        except Exception:
            pass
        raise
    live.close()
    result = concat_results(chunks)
    warn_saturation(result.joint_names, result.tau_motor_nm, [j.gearbox.torque_max_nm for j in robot.joints])
    return result


def _summary(result, wall_s: float, robot_name: str, case: str | None = None) -> dict:
    peaks = result.peak_stresses_pa()
    return {
        "robot": robot_name, "load_case": case,
        "mass_kg": result.mass_kg, "J_osc_m": result.J_osc_m, "t_task_s": result.t_task_s,
        "criteria": result.criteria.to_dict(),
        "cycle_end_s": result.cycle_end_s, "samples": int(result.t_s.size),
        "wall_s": wall_s, "real_time_factor": (result.t_s[-1] / wall_s) if wall_s > 0 else math.inf,
        "peak_stress_pa": {p: {"sigma": s, "tau": t, "material": result.point_materials.get(p, "")}
                           for p, (s, t) in peaks.items()},
    }


def run_simulate(args) -> int:
    settle_tol_m = check_settle_tol(DEFAULT_SETTLE_TOL_M if args.settle_tol_m is None else args.settle_tol_m,
                                    "--settle-tol")

    output = _checked_output(args)       # before the simulation: a bad -o costs no minutes
    robot = load_robot(args.robot, args.overrides)
    case = robot.load_cases[0].name if robot.load_cases else None
    if args.case is not None:       # that case alone: the robot with its trajectory, no load_cases
        chosen = select_case(robot.load_cases, args.case)
        case = chosen.name
        robot = load_robot(args.robot, [*args.overrides, *case_overrides(chosen).items()])
    if args.cycles is not None and args.cycles < 1:
        raise UserError(f"--cycles = {args.cycles} must be >= 1")
    cycles = args.cycles if args.cycles is not None else int(robot.trajectory_spec.get("cycles", 1))
    rate = args.rate if args.rate is not None else robot.sim.rate_hz
    if not (rate > 0 and math.isfinite(rate)):
        raise UserError(f"--rate = {rate} must be a positive number")
    t0 = time.perf_counter()
    if args.rerun is not None:
        result = _simulate_live(robot, args.rerun, cycles=cycles, rate_hz=rate, settle_tol_m=settle_tol_m)
    else:
        result = simulate(robot, cycles=cycles, rate_hz=rate, settle_tol_m=settle_tol_m)
    wall = time.perf_counter() - t0
    if output is not None:
        write_run_mcap(output, result)
    s = _summary(result, wall, robot.name, case)
    if args.json:
        if args.output:
            s["output"] = args.output
        json.dump(s, sys.stdout, indent=2, allow_nan=False)
        print()
        return 0
    if case is not None:
        print(f"load case: {case}" + ("" if args.case else " (the first of load_cases; --case NAME for another)"))
    print(f"robot: {robot.name}   task: {seconds_text(result.t_task_s)} s ({cycles} cycle(s)), "
          f"{result.t_s.size} samples at {rate:g} Hz, simulated in {wall:.2f} s wall "
          f"({s['real_time_factor']:.1f}x real time)")
    print(f"moved mass m(p): {result.mass_kg:.3f} kg")
    print(f"J_osc (max end-effector error): {result.J_osc_m * 1e3:.3f} mm")
    print(criteria_text(result.criteria))
    print("peak root stresses:")
    print(f"  {'point':<18} {'|sigma| MPa':>12} {'|tau| MPa':>10}  material")
    for p, d in s["peak_stress_pa"].items():
        print(f"  {p:<18} {d['sigma'] / 1e6:>12.2f} {d['tau'] / 1e6:>10.2f}  {d['material']}")
    if args.output:
        print(f"wrote {args.output}")
    return 0


def criteria_text(crit) -> str:
    """The run criteria (criteria.py) as indented human lines, in display units."""
    lines = ["quality criteria (paper sec. 3.2):"]
    for name, v in crit.values().items():
        c = CRITERIA[name]
        note = ""
        if name == "t_settle":
            note = f"  (band {crit.settle_tol_m * 1e3:g} mm" + (", not settled within a dwell: lower bound)"
                                                               if crit.t_settle_bound else ")")
        lines.append(f"  {name:<14} {v * c.display_factor:>10.4g} {c.display_unit:<4}{note}")
    return "\n".join(lines)


def _parse_pose(text: str | None):
    if text is None:
        return None
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UserError(f"--pose {text!r} must be comma-separated joint angles in rad") from None


def run_modes(args) -> int:
    if args.count < 1:
        raise UserError(f"--count = {args.count} must be at least 1 (the number of modes to print)")
    robot = load_robot(args.robot, args.overrides)
    modes = robot_modes(robot, _parse_pose(args.pose))
    if args.json:
        json.dump(modes.to_dict(), sys.stdout, indent=1, allow_nan=False)
        print()
        return 0
    pose = ", ".join(f"{x:.4g}" for x in modes.pose_rad)
    print(f"robot: {robot.name}   pose: [{pose}] rad   motors held, linearised about the static equilibrium")
    print(f"  {'mode':>4} {'f (Hz)':>10}  dominant coordinate")
    for i, (f, s) in enumerate(zip(modes.frequencies_hz, modes.shapes, strict=True)):
        if i >= args.count:
            break
        k = int(abs(s).argmax())
        print(f"  {i + 1:>4} {f:>10.2f}  {modes.coordinate_names[k]}")
    return 0
