"""Eigenfrequencies and mode shapes of the robot linearised at a pose, motors held (q_M fixed).

The linearisation is taken about the static equilibrium under gravity with the motors locked at
the pose (q_M = pose; the gear springs then hold the links): M_zz(z*) and K = -d rhs_z / dz at z*,
by central differences of the equations of motion (gear stiffness, K_el and the gravity
stiffness), symmetrised; eigenvalues of K x = omega^2 M x.  Kinematically driven joints are held
too.  Damping is left out (undamped eigenfrequencies).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh
from scipy.optimize import root

from flexrobot_common.errors import UserError

from .model import build_model, mass_and_rhs


@dataclass
class Modes:
    pose_rad: np.ndarray
    coordinate_names: list[str]        # the free coordinates z (q_A of the free joints, q_e)
    frequencies_hz: np.ndarray         # ascending
    shapes: np.ndarray                 # (n_modes, n_z), each scaled to max |component| = 1
    equilibrium: np.ndarray            # full q* of the static equilibrium under gravity

    def to_dict(self) -> dict:
        return {"pose_rad": [float(x) for x in self.pose_rad],
                "coordinates": list(self.coordinate_names),
                "modes": [{"index": i + 1, "frequency_hz": float(f),
                           "shape": [float(x) for x in s]}
                          for i, (f, s) in enumerate(zip(self.frequencies_hz, self.shapes, strict=True))]}


def held_equilibrium(robot, pose_rad, model=None):
    """Static equilibrium under gravity with the motors (and driven joints) held at pose_rad:
    returns (model, q*, free_z) with q* the full coordinate vector (q_M = pose)."""
    model = model if model is not None else build_model(robot)
    D = model.data
    nj, n = D.nj, D.n
    pose = np.asarray(pose_rad, float).reshape(-1)
    held = np.array([j.prescribed for j in robot.joints])
    free_z = np.ones(n - nj, bool)
    free_z[:nj][held] = False
    q_base = model.rigid_state(pose)
    zeros_v = np.zeros(n)
    zeros_tau = np.zeros(nj)

    def full(z):
        q = q_base.copy()
        zz = q[nj:].copy()
        zz[free_z] = z
        q[nj:] = zz
        return q

    def resid(z):
        _, rhs = mass_and_rhs(full(z), zeros_v, zeros_tau, D)
        return rhs[nj:][free_z]

    z0 = q_base[nj:][free_z]
    sol = root(resid, z0, method="hybr", options={"xtol": 1e-14})
    left = float(np.abs(resid(sol.x)).max())
    tol = 1e-6 * max(1.0, float(np.abs(resid(z0)).max()))
    if not left <= tol:     # the residual, not root's message (which may read "converged")
        raise UserError(f"no static equilibrium found at the pose {np.round(pose, 6).tolist()} rad: the largest "
                        f"generalized force left is {left:.3g} (tolerance {tol:.3g})")
    return model, full(sol.x), free_z, resid, full


def robot_modes(robot, pose_rad=None, *, eps: float = 1e-7) -> Modes:
    """Linearised modes at pose_rad (default: the first trajectory waypoint)."""
    nj = len(robot.joints)
    if pose_rad is None:
        pose = np.array(robot.trajectory().waypoints_rad[0], float)
    else:
        pose = np.asarray(pose_rad, float).reshape(-1)
        if pose.size != nj:
            raise UserError(f"--pose has {pose.size} values, the robot has {nj} joints "
                            f"({', '.join(robot.joint_names)})")
        if not np.all(np.isfinite(pose)):
            raise UserError("--pose values must be finite numbers (rad)")
        for i, (j, q) in enumerate(zip(robot.joints, pose, strict=True)):
            if not j.q_min_rad <= q <= j.q_max_rad:
                raise UserError(f"--pose: {j.name} = {q:g} rad is outside joints.{i + 1}.limits "
                                f"[{j.q_min_rad:g}, {j.q_max_rad:g}] rad")
    try:
        return _modes_at(robot, pose, eps)
    except np.linalg.LinAlgError as exc:   # a singular mass matrix: the Ritz basis lost its digits
        raise UserError(f"the linearised model at the pose is numerically singular ({exc}); use fewer "
                        f"shape functions or simulation.shape_functions.kind: eigen") from None


def _modes_at(robot, pose, eps) -> Modes:
    nj = len(robot.joints)
    model, q_eq, free_z, resid, full = held_equilibrium(robot, pose)
    D = model.data
    n = D.n
    names = model.coordinate_names()[nj:]
    z_eq = q_eq[nj:][free_z]
    m = z_eq.size
    K = np.zeros((m, m))
    for i in range(m):
        dz = np.zeros(m)
        dz[i] = eps
        K[:, i] = -(resid(z_eq + dz) - resid(z_eq - dz)) / (2 * eps)
    K = 0.5 * (K + K.T)
    M, _ = mass_and_rhs(q_eq, np.zeros(n), np.zeros(nj), D)
    Mz = M[nj:, nj:][np.ix_(free_z, free_z)]
    lam, vec = eigh(K, Mz)
    lam = np.clip(lam, 0.0, None)
    shapes = vec.T
    shapes = shapes / np.abs(shapes).max(axis=1, keepdims=True)
    return Modes(pose_rad=pose, coordinate_names=[nm for nm, f in zip(names, free_z, strict=True) if f],
                 frequencies_hz=np.sqrt(lam) / (2 * np.pi), shapes=shapes, equilibrium=q_eq)
