"""`flexrobot trajectory`: plan (or read) a robot's load case and print it against its limits.

    flexrobot trajectory [--robot FILE] [--set KEY=VALUE ...] [-o traj.csv] [--plot traj.png] [--json]

Prints the duration, and per joint the peak velocity, acceleration and the rigid robot's motor torque
(time_optimal.rigid_motor_torques: output side, reflected rotor inertia included) against the limits.
-o writes the load case sampled at simulation.rate_hz as `t,q1..qn,dq1..dqn,ddq1..ddqn`, which a
robot file takes back as `trajectory: {kind: file, path: traj.csv}`.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from flexrobot_common.human import seconds_text
from flexrobot_common.output_file import atomic_output, check_output
from flexrobot_common.paths import config_file

from .cli_sim import add_robot_arguments
from .dynamics.model import build_model
from .robot import DEFAULT_ROBOT, load_robot
from .time_optimal import rigid_motor_torques
from .trajectory_file import sample_cycle, write_trajectory_csv


def register(subparsers) -> None:
    p = subparsers.add_parser("trajectory", help="plan the load case of a robot and print it against its limits",
                              description="Plan (kind double_s or time_optimal) or read (kind file) the robot's "
                              "load case; print its duration and per-joint peak velocity, acceleration and motor "
                              "torque against the limits.")
    add_robot_arguments(p)
    p.add_argument("-o", "--output", metavar="TRAJ.csv",
                   help="write the load case at simulation.rate_hz as t,q1..qn,dq1..dqn,ddq1..ddqn (s, rad)")
    p.add_argument("--plot", metavar="TRAJ.png", help="plot joint velocities and motor torques against their limits")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run_trajectory)


def sampled(robot, traj, rate_hz: float):
    """(t, q, dq, ddq, tau_motor) of one cycle at rate_hz, end included."""
    t, q, dq, ddq = sample_cycle(traj, rate_hz)
    return t, q, dq, ddq, rigid_motor_torques(build_model(robot), q, dq, ddq)


def summary(robot, traj, plan_s: float, rate_hz: float) -> tuple[dict, tuple]:
    t, q, dq, ddq, tau = sampled(robot, traj, rate_hz)
    spec = robot.trajectory_spec
    # a time-optimal plan's torque limit is torque_max x trajectory.torque_scale (time_optimal.py)
    scale = float(spec.get("torque_scale") or 1.0) if spec.get("kind") == "time_optimal" else 1.0
    joints = []
    for i, j in enumerate(robot.joints):
        joints.append({"name": j.name, "peak_velocity_rad_s": float(np.abs(dq[:, i]).max()),
                       "v_max_rad_s": _limit(spec.get("v_max"), i, j.v_max_rad_s),
                       "peak_acceleration_rad_s2": float(np.abs(ddq[:, i]).max()),
                       "a_max_rad_s2": _limit(spec.get("a_max"), i, None),
                       "peak_motor_torque_nm": float(np.abs(tau[:, i]).max()),
                       "torque_max_nm": scale * float(j.gearbox.torque_max_nm)})
    doc = {"robot": robot.name, "kind": spec.get("kind", "double_s"), "t_cycle_s": float(traj.t_cycle_s),
           "cycles": int(traj.cycles), "t_task_s": float(traj.t_task_s), "plan_s": plan_s,
           "rate_hz": rate_hz, "joints": joints}
    return doc, (t, q, dq, ddq, tau)


def _limit(value, i, joint_limit):
    """The load case's own limit of joint i (scalar or per joint), capped by the joint's, or None."""
    own = None
    if isinstance(value, list) and i < len(value) and isinstance(value[i], int | float):
        own = float(value[i])
    elif isinstance(value, int | float) and not isinstance(value, bool):
        own = float(value)
    lims = [x for x in (own, joint_limit) if x is not None and np.isfinite(x)]
    return min(lims) if lims else None


def plot(path, robot, data, doc) -> None:
    import matplotlib  # why: heavy optional dependency, only --plot needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # why: after choosing the non-interactive backend

    t, _, dq, _, tau = data
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, j in enumerate(doc["joints"]):
        line, = a1.plot(t, dq[:, i], label=j["name"])
        if j["v_max_rad_s"] is not None:
            a1.axhline(j["v_max_rad_s"], color=line.get_color(), ls=":", lw=0.8)
            a1.axhline(-j["v_max_rad_s"], color=line.get_color(), ls=":", lw=0.8)
        line, = a2.plot(t, tau[:, i], label=j["name"])
        a2.axhline(j["torque_max_nm"], color=line.get_color(), ls=":", lw=0.8)
        a2.axhline(-j["torque_max_nm"], color=line.get_color(), ls=":", lw=0.8)
    a1.set_ylabel("joint velocity [rad/s]")
    a2.set_ylabel("motor torque (output side) [N m]")
    a2.set_xlabel("t [s]")
    a1.set_title(f"{doc['robot']}: {doc['kind']} load case, t_cycle {doc['t_cycle_s']:.4g} s (dotted: limits)")
    a1.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def run_trajectory(args) -> int:
    robot_file = args.robot if args.robot is not None else config_file(DEFAULT_ROBOT)
    inputs = [robot_file]
    out = check_output(args.output, "-o", inputs=inputs, suffix=".csv") if args.output else None
    fig = check_output(args.plot, "--plot", inputs=inputs, suffix=".png") if args.plot else None
    robot = load_robot(args.robot, args.overrides)
    path = robot.trajectory_spec.get("path")
    for o, opt in ((out, "-o"), (fig, "--plot")):
        if o is not None and isinstance(path, str):
            check_output(o, opt, inputs=[path])
    t0 = time.perf_counter()
    traj = robot.trajectory(cycles=1)
    plan_s = time.perf_counter() - t0
    doc, data = summary(robot, traj, plan_s, robot.sim.rate_hz)
    doc["cycles"] = int(robot.trajectory_spec.get("cycles", 1))
    doc["t_task_s"] = doc["cycles"] * doc["t_cycle_s"]
    if out is not None:
        t, q, dq, ddq, _ = data
        with atomic_output(out) as tmp:
            write_trajectory_csv(tmp, t, q, dq, ddq)
    if fig is not None:
        plot(fig, robot, data, doc)
    if args.json:
        json.dump(doc, sys.stdout, indent=2, allow_nan=False)
        print()
        return 0
    print(f"robot: {robot.name}   load case: {doc['kind']}, cycle {seconds_text(doc['t_cycle_s'])} s x "
          f"{doc['cycles']} = task {seconds_text(doc['t_task_s'])} s (planned in {plan_s:.3f} s)")
    print(f"  {'joint':<12} {'|dq| rad/s':>11} {'limit':>7} {'|ddq| rad/s2':>13} {'limit':>7} "
          f"{'|tau_M| N m':>12} {'limit':>7} {'use':>6}")
    for j in doc["joints"]:
        v_lim = "-" if j["v_max_rad_s"] is None else f"{j['v_max_rad_s']:.4g}"
        a_lim = "-" if j["a_max_rad_s2"] is None else f"{j['a_max_rad_s2']:.4g}"
        use = j["peak_motor_torque_nm"] / j["torque_max_nm"]
        print(f"  {j['name']:<12} {j['peak_velocity_rad_s']:>11.4g} {v_lim:>7} {j['peak_acceleration_rad_s2']:>13.4g} "
              f"{a_lim:>7} {j['peak_motor_torque_nm']:>12.4g} {j['torque_max_nm']:>7.4g} {100 * use:>5.1f}%")
    for o in (out, fig):
        if o is not None:
            print(f"wrote {o}")
    return 0
