"""Imported once by the pool's forkserver: loads every simulation and fatigue kernel (from numba's
cache, which `make setup` fills; compiling them if it is cold), so every forked worker inherits
them warm instead of paying that cost per process, whatever the study's robot layout (direct or
recursive dynamics, prescribed joints). Never raises (a failing warm-up just means cold workers,
whose own errors are recorded per configuration)."""

try:
    from flexrobot_sim import kernels

    for _label, _run in kernels.GROUPS:
        if _label != "model functions":      # not on a study's path
            _run()
except Exception:  # warming is an optimisation only
    pass
