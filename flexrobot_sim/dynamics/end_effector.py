"""End-effector pose along a motion: position and frame of the last tip frame (issue 15).

The end-effector point is r_ee = r_tip + A_tip p_ee (p_ee: ModelData.ee_off, in the last link's
deformed tip frame, paper eq. (1) for the tip pose); its frame is the tip frame A_tip itself.

Two walks give it, one per model of the robot:
- the elastic robot at any q = (q_M, q_A, q_e): the chain walk (kinematics._chain_walk) of the root
  loads, which returns the pose it passes by with the loads (stress.root_loads_series; a simulation
  takes its actual path from there), at rest for end_effector_pose_series;
- the undeformed robot at link angles q_A (q_e = 0, straight links): the walk of the gravity
  compensation, rigid_robot.rigid_end_effector_pose_series: the desired path (q_A = q_d) and the
  stiff reference (the actual q_A) of a run.
"""

import numpy as np

from .stress import root_loads_series

__all__ = ["end_effector", "end_effector_pose_series", "end_effector_series"]


def end_effector_pose_series(Q, D):
    """(r_m (n, 3), R (n, 3, 3)): end-effector position [m] and frame rotation (world from tip
    frame) for each row of the full coordinate array Q (n, 2 nj + ne) = (q_M, q_A, q_e): the pose
    the root loads' chain walk passes by, at rest (a pose does not depend on the rates; a kernel of
    its own would cost ~3 s of cold compile, issue 17)."""
    Q = np.ascontiguousarray(np.atleast_2d(Q), dtype=float)
    rest = np.zeros_like(Q)
    _, r_m, R = root_loads_series(Q, rest, rest, D)
    return r_m, R


def end_effector_series(Q, D):
    """End-effector positions (n, 3) [m] for the rows of Q (n, 2 nj + ne)."""
    return end_effector_pose_series(Q, D)[0]


def end_effector(q, D):
    """End-effector position (3,) [m] at q = (q_M, q_A, q_e)."""
    return end_effector_pose_series(q, D)[0][0]
