"""Simple PD joint control on the motor side (paper section 3.3: the worst case for vibrations).

    tau_motor = sat( kp (q_d - q_M) + kd (dq_d - dq_M) + tau_g(q_d) ),  |tau_motor| <= tau_max

with the optional gravity compensation tau_g(q_d): the torques holding the rigid, undeformed robot
at the desired pose (model.gravity_torques), a feed-forward computed from the trajectory.  All
torques are referred to the gear output side.
"""

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class PDGains:
    kp: np.ndarray            # (nj,) N m / rad
    kd: np.ndarray            # (nj,) N m s / rad
    tau_max: np.ndarray       # (nj,) N m
    gravity_compensation: bool

    @classmethod
    def from_robot(cls, robot) -> "PDGains":
        return cls(kp=np.array([j.kp_nm_rad for j in robot.joints]),
                   kd=np.array([j.kd_nms_rad for j in robot.joints]),
                   tau_max=np.array([j.gearbox.torque_max_nm for j in robot.joints]),
                   gravity_compensation=bool(robot.gravity_compensation))


@njit(cache=True)
def pd_torque(q_M, dq_M, q_d, dq_d, tau_ff, kp, kd, tau_max):
    """Saturated PD motor torque (nj,) plus feed-forward (see module doc)."""
    tau = kp * (q_d - q_M) + kd * (dq_d - dq_M) + tau_ff
    return np.minimum(np.maximum(tau, -tau_max), tau_max)


def feedforward(model, gains: PDGains, q_d):
    """Gravity-compensation torques (n, nj) along the desired joint positions q_d (n, nj)."""
    from .model import gravity_torques_series

    q_d = np.ascontiguousarray(np.atleast_2d(q_d), dtype=float)
    if not gains.gravity_compensation:
        return np.zeros_like(q_d)
    return gravity_torques_series(q_d, model.data)
