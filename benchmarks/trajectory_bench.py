"""Time-optimal load case (issue 13): planning time of the default robot's time-optimal trajectory
(target: under 0.5 s, negligible in a study) and its duration against today's double-S.

Warm timings (toppra imported, numba kernels loaded, one plan done first), the median of --repeat
plans, each building its rigid model; the TOPP-RA grid is varied to show the duration has converged at the default grid.

Usage: python benchmarks/trajectory_bench.py [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import time

from flexrobot_sim.robot import load_robot
from flexrobot_sim.time_optimal import DEFAULT_GRID, plan_time_optimal

TARGET_PLAN_S = 0.5
TIME_OPTIMAL = ["trajectory.kind=time_optimal", "trajectory.j_max=null"]


def timed_plan(robot, spec, repeat: int) -> tuple[float, object]:
    times, traj = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        traj = plan_time_optimal(robot, spec)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), traj


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    double_s = load_robot().trajectory()
    robot = load_robot(overrides=TIME_OPTIMAL)
    t0 = time.perf_counter()
    plan_time_optimal(robot, robot.trajectory_spec)        # warm: imports, numba cache
    print(f"first plan (imports, numba kernels): {time.perf_counter() - t0:.2f} s")
    print(f"double-S cycle: {double_s.t_cycle_s:.4f} s, moves {', '.join(f'{x:.4f}' for x in double_s.segment_times_s)} s")
    for label, extra in (("default torque limits", {}), ("torque limits x10 (loose)", {"torque_scale": 10.0}),
                         ("torque limits x0.2 (binding)", {"torque_scale": 0.2})):
        spec = dict(robot.trajectory_spec, **extra)
        plan_s, traj = timed_plan(robot, spec, args.repeat)
        print(f"time-optimal, {label}: cycle {traj.t_cycle_s:.4f} s ({100 * (traj.t_cycle_s / double_s.t_cycle_s - 1):+.2f} % "
              f"vs double-S), moves {', '.join(f'{x:.4f}' for x in traj.segment_times_s)} s; "
              f"planned in {plan_s:.3f} s (target < {TARGET_PLAN_S} s: {'ok' if plan_s < TARGET_PLAN_S else 'MISSED'})")
    for grid in (50, 100, DEFAULT_GRID, 400):
        spec = dict(robot.trajectory_spec, grid=grid, torque_scale=0.2)
        plan_s, traj = timed_plan(robot, spec, max(1, args.repeat // 2))
        print(f"  grid {grid:4d} points/move (binding torque): cycle {traj.t_cycle_s:.6f} s, planned in {plan_s:.3f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
