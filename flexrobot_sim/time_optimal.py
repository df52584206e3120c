"""Time-optimal load case under joint velocity, acceleration and motor torque limits (paper sec. 3.3).

The path is today's pick-and-place path (flexrobot_sim.trajectory): straight lines in joint space
q(s) = q_k + s (q_{k+1} - q_k), s in [0, 1], rest to rest, with dwells.  Each move's path
parameterisation s(t) minimises the move time (the paper's cost: the end time) subject to

    |dq_i| <= v_max_i,   |ddq_i| <= a_max_i,
    |tau_i| <= torque_max_i,  tau = (M_AA(q) + diag(J_M,i i_G,i^2)) ddq + C(q, dq) dq + g(q),

the rigid robot's inverse dynamics of the reference configuration (elastic coordinates at rest) plus
the reflected rotor inertia, all referred to the gear output side like gearbox.torque_max.  The
optimum is found by TOPP-RA (Pham & Pham, "A New Approach to Time-Optimal Path Parameterization
Based on Reachability Analysis", IEEE T-RO 34(3), 2018; the toppra package) on `grid` points per
move, with a constant path acceleration between grid points (so s(t) is piecewise quadratic).

Smoothing: the optimum is bang-bang in the torque, which would kick the PD loop.  s(t) is passed
through a moving average of length T_f = `smoothing` (s):  s_f(t) = (1/T_f) int_{t-T_f}^{t} s(u) du.
The move stays rest to rest and lasts T_f longer; |ds_f| <= max |ds| and |dds_f| <= max |dds| (an
average never exceeds its extremes), so the velocity and acceleration limits hold exactly, and the
jerk is bounded, dddq = (ddq(t) - ddq(t - T_f)) / T_f <= (range of ddq) / T_f.  The torque depends on
the state too, so the smoothed plan is checked at `CHECK_SAMPLES` points per move; where it exceeds a
limit the torque limits are scaled down by the excess and the move planned again (a few rounds at
most), until the smoothed plan stays within TORQUE_TOL of every limit.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PPoly

from flexrobot_common.errors import UserError

from .dynamics.model import build_model, mass_and_rhs
from .dynamics.rigid_robot import gravity_torques_series
from .trajectory import WaypointCycle, _as_finite, _per_joint, _validate_waypoints

DEFAULT_SMOOTHING_S = 0.05      # moving-average length: shorter than the double-S jerk phase of the default robot
DEFAULT_GRID = 100              # TOPP-RA grid points per move: duration within 4e-4 of a 400-point grid (benchmark)
CHECK_SAMPLES = 200             # samples per move of the smoothed plan's torque check
TORQUE_TOL = 1e-3               # the smoothed plan may exceed a torque limit by this fraction at most
MAX_ROUNDS = 6

SPEC_KEYS = ("kind", "waypoints", "v_max", "a_max", "torque_scale", "smoothing", "grid", "dwell", "cycles")


# ----------------------------------------------------------------------------- rigid inverse dynamics
def rigid_terms(model, q_rad, dq_rad_s) -> tuple[np.ndarray, np.ndarray]:
    """(M_tot (n, nj, nj), h (n, nj)) of the rigid robot at (q, dq) (n, nj), so that the motor torques
    (output side) are tau = M_tot ddq + h: M_tot = M_AA + diag(J_M i_G^2), h = C(q, dq) dq + g(q);
    from model.mass_and_rhs with q_M = q_A and q_e = 0 (no gear deflection: rhs_A = -h_A)."""
    D = model.data
    nj = D.nj
    Q, V = (np.atleast_2d(np.asarray(x, float)) for x in (q_rad, dq_rad_s))
    M_tot = np.empty((Q.shape[0], nj, nj))
    h = np.empty((Q.shape[0], nj))
    q = np.zeros(D.n)
    v = np.zeros(D.n)
    zero = np.zeros(nj)
    for k in range(Q.shape[0]):
        q[:nj] = q[nj:2 * nj] = Q[k]
        v[:nj] = v[nj:2 * nj] = V[k]
        M, rhs = mass_and_rhs(q, v, zero, D)
        M_tot[k] = M[nj:2 * nj, nj:2 * nj]
        h[k] = -rhs[nj:2 * nj]
    M_tot[:, range(nj), range(nj)] += D.rotor      # J_M i_G^2 on the motor rows
    return M_tot, h


def rigid_motor_torques(model, q_rad, dq_rad_s, ddq_rad_s2) -> np.ndarray:
    """Motor torques (n, nj) (output side) moving the rigid robot along (q, dq, ddq) (n, nj):
    tau = (M_AA + J_M i_G^2) ddq + h_A (rigid_terms)."""
    M_tot, h = rigid_terms(model, q_rad, dq_rad_s)
    return np.einsum("kij,kj->ki", M_tot, np.atleast_2d(np.asarray(ddq_rad_s2, float))) + h


def rigid_model(robot):
    """build_model of the robot with its links' elastic coordinates removed: the same rigid joint
    torques (q_e = 0, the links' mass distributions kept), at a fraction of the cost."""
    links = tuple(dataclasses.replace(lk, shapes=dataclasses.replace(lk.shapes, n_v=0, n_w=0, n_t=0)) for lk in robot.links)
    return build_model(dataclasses.replace(robot, links=links))


def _torque_constraint(model, tau_lim):
    """toppra JointTorqueConstraint whose coefficients along a straight path come from one
    mass_and_rhs per grid point and one batched gravity call (toppra's own calls inv_dyn three
    times per point):
    tau = a(s) dds + b(s) ds^2 + c(s), a = M_tot q', b = h(q, q') - g(q), c = g(q)."""
    import toppra.constraint as tc  # why: heavy optional dependency, only the time-optimal kind needs it

    class StraightPathTorque(tc.JointTorqueConstraint):
        def compute_constraint_params(self, path, gridpoints):
            P, Ps = path.eval(gridpoints), path.evald(gridpoints)      # q'' = 0 on a straight line
            c = gravity_torques_series(np.ascontiguousarray(P), model.data)
            M_tot, h = rigid_terms(model, P, Ps)
            a = np.einsum("kij,kj->ki", M_tot, Ps)
            b = h - c
            dof = path.dof
            F = np.vstack([np.eye(dof), -np.eye(dof)])
            g = np.concatenate([self.tau_lim[:, 1], -self.tau_lim[:, 0]])
            return a, b, c, F, g, None, None

    return StraightPathTorque(None, tau_lim, np.zeros(tau_lim.shape[0]))


# ----------------------------------------------------------------------------- one move
@dataclass(frozen=True)
class MoveProfile:
    """s(t) of one rest-to-rest move: the raw optimum (piecewise quadratic, duration t_raw_s) and its
    moving average of length smoothing_s (module doc); the move lasts t_raw_s + smoothing_s."""

    s: PPoly                # raw s(t) on [0, t_raw_s]
    s_int: PPoly            # its antiderivative
    t_raw_s: float
    smoothing_s: float

    @property
    def duration_s(self) -> float:
        return self.t_raw_s + self.smoothing_s

    def _raw(self, u, order):
        """Raw s and its derivatives extended outside [0, T]: rest at 0 before, at 1 after."""
        T = self.t_raw_s
        uc = np.clip(u, 0.0, T)
        if order == -1:
            return self.s_int(uc) + np.maximum(u - T, 0.0)
        if order == 0:
            return self.s(uc)
        return np.where((u >= 0) & (u <= T), self.s(uc, order), 0.0)

    def evaluate(self, u):
        """(s, ds, dds, ddds) at local times u (any shape)."""
        u = np.asarray(u, float)
        tf = self.smoothing_s
        if tf <= 0:
            return self._raw(u, 0), self._raw(u, 1), self._raw(u, 2), np.zeros_like(u)
        return tuple((self._raw(u, k) - self._raw(u - tf, k)) / tf for k in (-1, 0, 1, 2))


def _profile_from_grid(gridpoints, sd, smoothing_s: float) -> MoveProfile:
    """MoveProfile with constant path acceleration between grid points (TOPP-RA's parametrisation)."""
    ds = np.diff(gridpoints)
    dt = 2.0 * ds / (sd[:-1] + sd[1:])
    acc = (sd[1:] ** 2 - sd[:-1] ** 2) / (2.0 * ds)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    coeffs = np.vstack([acc / 2.0, sd[:-1], gridpoints[:-1]])        # s = s_k + sd_k u + acc u^2 / 2
    s = PPoly(coeffs, t)
    return MoveProfile(s=s, s_int=s.antiderivative(), t_raw_s=float(t[-1]), smoothing_s=smoothing_s)


def _line_path(q0, dq):
    """toppra geometric path of one straight move q(s) = q0 + s dq, s in [0, 1]."""
    import toppra.interpolator  # why: toppra is a heavy optional import, only this kind needs it

    class LinePath(toppra.interpolator.AbstractGeometricPath):
        def __call__(self, path_positions, order=0):
            s = np.atleast_1d(np.asarray(path_positions, float))
            if order == 0:
                out = q0 + s[:, None] * dq
            elif order == 1:
                out = np.broadcast_to(dq, (s.size, dq.size)).copy()
            else:
                out = np.zeros((s.size, dq.size))
            return out if np.ndim(path_positions) else out[0]

        @property
        def dof(self):
            return dq.size

        @property
        def path_interval(self):
            return np.array([0.0, 1.0])

        @property
        def waypoints(self):
            return None

    return LinePath()


def plan_move(model, q0, q1, v_max, a_max, torque_max, *, smoothing_s=DEFAULT_SMOOTHING_S,
              grid=DEFAULT_GRID, where="trajectory") -> MoveProfile:
    """Minimum-time rest-to-rest move q0 -> q1 under the limits (module doc), smoothed and checked."""
    import toppra  # why: heavy optional dependency, only the time-optimal kind needs it
    import toppra.algorithm
    import toppra.constraint as tc

    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    dq = q1 - q0
    if not np.any(dq):
        return MoveProfile(s=PPoly(np.zeros((1, 1)), [0.0, 1e-300]), s_int=PPoly(np.zeros((2, 1)), [0.0, 1e-300]),
                           t_raw_s=0.0, smoothing_s=0.0)
    logging.getLogger("toppra").setLevel(logging.ERROR)   # an infeasible path is our UserError, not its log
    path = _line_path(q0, dq)
    grid_s = np.linspace(0.0, 1.0, grid + 1)
    scale = 1.0
    for _ in range(MAX_ROUNDS):
        lim = torque_max * scale
        constraints = [tc.JointVelocityConstraint(np.column_stack([-v_max, v_max])),
                       tc.JointAccelerationConstraint(np.column_stack([-a_max, a_max])),
                       _torque_constraint(model, np.column_stack([-lim, lim]))]
        algo = toppra.algorithm.TOPPRA(constraints, path, gridpoints=grid_s, solver_wrapper="seidel")
        data = algo.compute_parameterization(0.0, 0.0, return_data=True)
        sd = None if data is None or algo.problem_data.sd_vec is None else np.asarray(algo.problem_data.sd_vec)
        if sd is None or not np.all(np.isfinite(sd)):
            raise UserError(f"{where}: no motion from {np.round(q0, 6).tolist()} to {np.round(q1, 6).tolist()} rad "
                            f"respects the motor torque limits (the motors cannot even hold the arm on this path)")
        prof = _profile_from_grid(grid_s, np.maximum(sd, 0.0), smoothing_s)
        tau = _move_torques(model, q0, dq, prof)
        excess = float(np.max(np.abs(tau).max(axis=0) / torque_max))
        if excess <= 1.0 + TORQUE_TOL:
            return prof
        scale /= excess * (1.0 + TORQUE_TOL)
    raise UserError(f"{where}: the smoothed move from {np.round(q0, 6).tolist()} rad exceeds the motor torque limit "
                    f"by {100 * (excess - 1):.3g} % after {MAX_ROUNDS} re-plans; lower trajectory.smoothing")


def _move_torques(model, q0, dq, prof: MoveProfile, n: int = CHECK_SAMPLES) -> np.ndarray:
    u = np.linspace(0.0, prof.duration_s, n)
    s, sd, sdd, _ = prof.evaluate(u)
    return rigid_motor_torques(model, q0 + s[:, None] * dq, sd[:, None] * dq, sdd[:, None] * dq)


# ----------------------------------------------------------------------------- the cyclic trajectory
@dataclass
class TimeOptimalTrajectory(WaypointCycle):
    """Cyclic pick-and-place trajectory with time-optimal moves; same interface as trajectory.Trajectory.

    Move k goes from waypoints_rad[k] to waypoints_rad[(k + 1) % K] during
    [segment_start_s[k], segment_start_s[k] + segment_times_s[k]] of each cycle, then dwells
    dwell_s[(k + 1) % K] there.  Outside [0, t_task_s] the robot rests at waypoints_rad[0].
    """

    waypoints_rad: np.ndarray
    dwell_s: np.ndarray
    cycles: int
    t_cycle_s: float
    t_task_s: float
    segment_times_s: np.ndarray
    segment_start_s: np.ndarray
    moves: list[MoveProfile]
    kind: str = "time_optimal"

    def _path(self, t_s):
        t, k, u = self.local_time(t_s)
        out = [np.zeros(t.shape) for _ in range(4)]
        for m, prof in enumerate(self.moves):
            sel = k == m
            if np.any(sel):
                for o, x in zip(out, prof.evaluate(u[sel]), strict=True):
                    o[sel] = x
        return k, out

    def sample(self, t_s):
        """Desired joint position, velocity, acceleration at times t_s (any shape S): each S + (nj,)."""
        k, (s, sd, sdd, _) = self._path(t_s)
        d = self.deltas_rad[k]
        return self.waypoints_rad[k] + d * s[..., None], d * sd[..., None], d * sdd[..., None]

    def jerk(self, t_s):
        k, (_, _, _, sddd) = self._path(t_s)
        return self.deltas_rad[k] * sddd[..., None]

    def peaks(self, n_per_move: int = CHECK_SAMPLES) -> dict[str, np.ndarray]:
        """Per-joint peaks (nj,) of |dq|, |ddq|, |dddq| sampled at n_per_move points per move."""
        out = {key: np.zeros(self.n_joints) for key in ("velocity", "acceleration", "jerk")}
        for m, prof in enumerate(self.moves):
            _, sd, sdd, sddd = prof.evaluate(np.linspace(0.0, prof.duration_s, n_per_move))
            d = np.abs(self.deltas_rad[m])
            for key, x in (("velocity", sd), ("acceleration", sdd), ("jerk", sddd)):
                out[key] = np.maximum(out[key], d * np.abs(x).max(initial=0.0))
        return out


def _positive_float(spec, key, where, default, *, allow_zero=False):
    v = spec.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise UserError(f"{where}.{key} = {v!r} must be a number {'>=' if allow_zero else '>'} 0")
    return float(v)


def plan_time_optimal(robot, spec: dict, *, cycles: int | None = None, where: str = "trajectory",
                      model=None) -> TimeOptimalTrajectory:
    """Plan {kind: time_optimal, waypoints, v_max, a_max, dwell, cycles, smoothing (s), grid,
    torque_scale} for `robot` (its gearboxes' torque_max times torque_scale, its rigid dynamics;
    see module doc).  `model`: the build_model(robot) to use (the reference configuration's)."""
    spec = {k: v for k, v in spec.items() if v is not None}   # `--set trajectory.j_max=null` drops a key
    for key in spec:
        if key not in SPEC_KEYS:
            hint = " (the jerk is set by trajectory.smoothing)" if key == "j_max" else ""
            raise UserError(f"{where}.{key} is not a key of kind time_optimal{hint} (allowed: {', '.join(SPEC_KEYS)})")
    for key in ("waypoints", "v_max", "a_max"):
        if key not in spec:
            raise UserError(f"{where}.{key} is missing")
    wp = _validate_waypoints(spec["waypoints"], where)
    nj = len(robot.joints)
    if wp.shape[1] != nj:
        raise UserError(f"{where}.waypoints have {wp.shape[1]} joint values each, the robot has {nj} joints")
    # the joints' own limits.v_max bound the plan too (the double-S kind refuses a v_max above them)
    v = np.minimum(_per_joint(f"{where}.v_max", spec["v_max"], nj), [j.v_max_rad_s for j in robot.joints])
    a = _per_joint(f"{where}.a_max", spec["a_max"], nj)
    tau_scale = _positive_float(spec, "torque_scale", where, 1.0)
    smoothing = _positive_float(spec, "smoothing", where, DEFAULT_SMOOTHING_S, allow_zero=True)
    grid = spec.get("grid", DEFAULT_GRID)
    if isinstance(grid, bool) or not isinstance(grid, int) or not 10 <= grid <= 100000:
        raise UserError(f"{where}.grid = {grid!r} must be an integer in 10..100000 (TOPP-RA points per move)")
    K = wp.shape[0]
    dw = _as_finite(f"{where}.dwell", spec.get("dwell", 0.0))
    dw = np.full(K, float(dw)) if dw.ndim == 0 else dw
    if dw.shape != (K,) or (dw < 0).any():
        raise UserError(f"{where}.dwell must be one number >= 0 or one per waypoint ({K})")
    n = spec.get("cycles", 1) if cycles is None else cycles
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise UserError(f"{where}.cycles = {n!r} must be an integer >= 1")
    model = rigid_model(robot) if model is None else model
    tau_max = tau_scale * np.array([j.gearbox.torque_max_nm for j in robot.joints])
    moves = [plan_move(model, wp[k], wp[(k + 1) % K], v, a, tau_max, smoothing_s=smoothing, grid=grid, where=where)
             for k in range(K)]
    T = np.array([m.duration_s for m in moves])
    dwell_after = np.roll(dw, -1)
    start = np.concatenate([[0.0], np.cumsum(T + dwell_after)[:-1]])
    t_cycle = float(np.sum(T + dwell_after))
    if t_cycle <= 0:
        raise UserError(f"{where}: all waypoints coincide and the dwell is 0, the cycle has no duration")
    return TimeOptimalTrajectory(waypoints_rad=wp, dwell_s=dw, cycles=int(n), t_cycle_s=t_cycle,
                                 t_task_s=int(n) * t_cycle, segment_times_s=T, segment_start_s=start, moves=moves)


__all__ = ["MoveProfile", "TimeOptimalTrajectory", "plan_move", "plan_time_optimal", "rigid_motor_torques"]
