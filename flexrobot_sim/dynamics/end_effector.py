"""End-effector frame along a motion: position and rotation of the last tip frame (issue 15).

The end-effector point is r_ee = r_tip + A_tip p_ee (p_ee: ModelData.ee_off, in the last link's
deformed tip frame, paper eq. (1) for the tip pose); its frame is the tip frame A_tip itself.  Both
come from the same position-only walk along the chain as kinematics.end_effector
(kinematics._end_effector_into), which leaves A_tip in its scratch.
"""

import numpy as np
from numba import njit

from .kinematics import _end_effector_into, end_effector, end_effector_series

__all__ = ["end_effector", "end_effector_pose_series", "end_effector_series"]


@njit(cache=True)
def _pose_series(Q, D, r_m, R):
    S = np.empty((4, 3, 3))
    for i in range(Q.shape[0]):
        _end_effector_into(Q[i], D, S, r_m[i])
        for a in range(3):              # S[0]: the last tip frame of the walk
            for b in range(3):
                R[i, a, b] = S[0, a, b]


def end_effector_pose_series(Q, D):
    """(r_m (n, 3), R (n, 3, 3)): end-effector position [m] and frame rotation (world from tip
    frame) for each row of the full coordinate array Q (n, 2 nj + ne) = (q_M, q_A, q_e)."""
    Q = np.ascontiguousarray(np.atleast_2d(Q), dtype=float)
    r_m = np.empty((Q.shape[0], 3))
    R = np.empty((Q.shape[0], 3, 3))
    _pose_series(Q, D, r_m, R)
    return r_m, R
