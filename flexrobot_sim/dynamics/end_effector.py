"""End-effector pose series: position and orientation of the end-effector frame E (paper sec. 3.2,
I r_E and the frame whose orientation I phi_E describes).

STOP-GAP (issue 19): a plain Python loop over the samples calling today's `kinematics.chain`
(its `ee_r` and last tip frame `A`, in which the end-effector offset is fixed) once per row.
The one-chain-walk rewrite of the dynamics package replaces this file with a compiled version of
the same signature; until then this is the only place that loops over samples in Python.
"""

from __future__ import annotations

import numpy as np

from .kinematics import chain


def end_effector_pose_series(Q, D) -> tuple[np.ndarray, np.ndarray]:
    """Position r_m (n, 3) and rotation matrix R (n, 3, 3) (columns: the end-effector frame's axes
    in world coordinates) for each row of the full coordinate array Q (n, n_q) = (q_M, q_A, q_e)."""
    Q = np.ascontiguousarray(np.atleast_2d(np.asarray(Q, dtype=float)))
    n = Q.shape[0]
    r_m = np.empty((n, 3))
    R = np.empty((n, 3, 3))
    zero = np.zeros(Q.shape[1])
    for i in range(n):              # stop-gap: one chain walk per sample (see the module doc)
        out = chain(Q[i], zero, D)
        r_m[i] = out[14]
        R[i] = out[15]
    return r_m, R


__all__ = ["end_effector_pose_series"]
