"""Simple PD joint control on the motor side (paper section 3.3: the worst case for vibrations).

    tau_motor = sat( kp (q_d - q_M) + kd (dq_d - dq_M) + tau_g(q_d) ),  |tau_motor| <= tau_max

with the optional gravity compensation tau_g(q_d): the torques holding the rigid, undeformed robot
at the desired pose (rigid_robot.gravity_torques), a feed-forward computed from the trajectory.  All
torques are referred to the gear output side.
"""

from dataclasses import dataclass

import numpy as np
from numba import njit

from .jit import kernel
from .rigid_robot import gravity_torques_series
from .solver_interface import ControllerGains


@dataclass(frozen=True)
class PDGains:
    kp: np.ndarray            # (nj,) N m / rad
    kd: np.ndarray            # (nj,) N m s / rad
    tau_max: np.ndarray       # (nj,) N m
    gravity_compensation: bool

    def controller(self) -> ControllerGains:
        """The stepper's named gains (solver_interface.ControllerGains)."""
        return ControllerGains(kp=self.kp, kd=self.kd, tau_max=self.tau_max)

    @classmethod
    def from_robot(cls, robot) -> "PDGains":
        return cls(kp=np.array([j.kp_nm_rad for j in robot.joints]),
                   kd=np.array([j.kd_nms_rad for j in robot.joints]),
                   tau_max=np.array([j.gearbox.torque_max_nm for j in robot.joints]),
                   gravity_compensation=bool(robot.gravity_compensation))


@njit(cache=True, inline="always")   # tiny, called once per Newton iteration of the steppers
def pd_torque_into(q_M, dq_M, q_d, dq_d, tau_ff, kp, kd, tau_max, tau):
    """The PD law of the module doc, the one place it is written: tau[j] for j < tau.size (q_M, dq_M
    may be longer, e.g. the full q, v whose first nj entries are the motor angles); no temporaries,
    and a NaN torque stays NaN (like np.clip)."""
    for j in range(tau.size):
        t = kp[j] * (q_d[j] - q_M[j]) + kd[j] * (dq_d[j] - dq_M[j]) + tau_ff[j]
        if t < -tau_max[j]:
            t = -tau_max[j]
        if t > tau_max[j]:
            t = tau_max[j]
        tau[j] = t


@kernel
def pd_torque(q_M, dq_M, q_d, dq_d, tau_ff, kp, kd, tau_max):
    """Saturated PD motor torque (nj,) plus feed-forward (see module doc)."""
    tau = np.empty(kp.size)
    pd_torque_into(q_M, dq_M, q_d, dq_d, tau_ff, kp, kd, tau_max, tau)
    return tau


def feedforward(model, gains: PDGains, q_d):
    """Gravity-compensation torques (n, nj) along the desired joint positions q_d (n, nj)."""
    q_d = np.ascontiguousarray(np.atleast_2d(q_d), dtype=float)
    if not gains.gravity_compensation:
        return np.zeros_like(q_d)
    return gravity_torques_series(q_d, model.data)
