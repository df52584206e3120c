"""Imported once by the pool's forkserver: runs a tiny simulation so the numba kernels are
compiled (or loaded from numba's cache) once, and every forked worker inherits them warm
instead of paying that cost per process. Never raises (a failing warm-up just means cold
workers, whose own errors are recorded per configuration)."""

try:
    from flexrobot_sim.robot import load_robot
    from flexrobot_sim.simulate import simulate

    # a 0.6 mrad move of the default robot: the same kernels and types as any study run
    simulate(load_robot(None, {"trajectory.waypoints": [[0.0, 0.3, -0.6], [0.0006, 0.3006, -0.6006]],
                               "trajectory.dwell": 0.0}), cycles=1, rate_hz=200.0)
except Exception:  # warming is an optimisation only
    pass
