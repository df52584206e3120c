"""Checks of a simulation run before it starts (can the motors hold the arm, do its arrays fit in
memory) and after it ended (did the motors saturate for much of the task).  Errors are UserError
naming the key to change; the after-run finding is a FlexrobotWarning (one `flexrobot: warning:` line).
"""

from __future__ import annotations

import numpy as np
import psutil

from flexrobot_common.errors import UserError, warn

MEMORY_FRACTION = 0.5          # of the available memory a whole-run simulate() may take
SATURATION_WARN_FRACTION = 0.1  # of the samples with a motor at its torque limit


def check_gravity_hold(robot, tau_gravity_nm) -> None:
    """The static start needs |tau_g(q_d(0))| <= torque_max at every driven joint (the rigid arm's
    gravity torques, output side, control.py); else the arm falls through its limits."""
    for i, (j, tg) in enumerate(zip(robot.joints, np.asarray(tau_gravity_nm, float), strict=True)):
        tmax = j.gearbox.torque_max_nm
        if not j.prescribed and abs(tg) > tmax:
            raise UserError(f"joints.{i + 1}.gearbox.torque_max = {tmax:g} N m cannot hold the arm against gravity "
                            f"at the start pose q_d(0): {j.name} needs {abs(tg):.4g} N m (output side)")


def floats_per_sample(n_coords: int, n_joints: int, n_links: int, n_points: int, substeps: int) -> int:
    """8-byte values simulate() keeps per output sample at its peak: states and accelerations
    (and the stepper's copies), motor torques, desired motion, end effector, loads, stresses."""
    return (7 * n_coords + 9 * n_joints + (2 + 4 * n_joints) * substeps + 11 + 12 * n_links + 2 * n_points)


def check_memory(n_samples: int, floats: int, *, available_bytes: int | None = None) -> int:
    """Refuse a run whose arrays (n_samples x floats x 8 bytes) exceed MEMORY_FRACTION of the
    available memory, before anything is allocated; returns the estimate in bytes."""
    need = int(n_samples) * int(floats) * 8
    if available_bytes is None:
        available_bytes = int(psutil.virtual_memory().available)
    if need > MEMORY_FRACTION * available_bytes:
        raise UserError(f"the run needs about {_gib(need)} for {n_samples:.4g} samples, more than "
                        f"{MEMORY_FRACTION:.0%} of the {_gib(available_bytes)} available: simulate fewer cycles "
                        f"(--cycles) or at a lower rate (--rate, simulation.rate_hz)")
    return need


def _gib(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:.3g} GiB" if n_bytes >= 2**30 else f"{n_bytes / 2**20:.3g} MiB"


def warn_saturation(joint_names, tau_motor_nm, tau_max_nm) -> list[str]:
    """One warning per joint whose motor sat at its torque limit for more than
    SATURATION_WARN_FRACTION of the samples (the PD law then no longer tracks q_d)."""
    tau = np.asarray(tau_motor_nm, float)
    if tau.size == 0:
        return []
    limit = np.asarray(tau_max_nm, float)
    at_limit = np.abs(tau) >= limit * (1 - 1e-9)
    fraction = at_limit.mean(axis=0)
    out = []
    for name, f, tm in zip(joint_names, fraction, limit, strict=True):
        if f > SATURATION_WARN_FRACTION:
            msg = (f"the {name} motor is at its torque limit {tm:g} N m for {f:.0%} of the task: "
                   f"it cannot follow the trajectory (raise torque_max, or slow the trajectory)")
            warn(msg)
            out.append(msg)
    return out
