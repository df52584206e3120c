"""Representative load case (paper section 3.3): cyclic pick-and-place trajectory in joint space.

The path runs through waypoints q_0, ..., q_{K-1} (K >= 2, rad) and back to q_0; every move is a
straight line in joint space, rest to rest, followed by a dwell at the reached waypoint:

    cycle = [q_0 -> q_1, dwell_1, q_1 -> q_2, dwell_2, ..., q_{K-1} -> q_0, dwell_0]

repeated `cycles` times, so cycles chain smoothly (q, dq, ddq continuous, the cycle is periodic).

Each move is the time-optimal jerk-limited "double-S" (7-phase) profile, closed form of
Biagiotti & Melchiorri, "Trajectory Planning for Automatic Machines and Robots", Springer 2008,
sec. 3.4 (eqs. 3.25-3.30, case v0 = v1 = 0).  Synchronisation: all joints follow one path parameter
s(t) in [0, 1], q(t) = q_k + (q_{k+1} - q_k) s(t), and s(t) is the double-S for the distance 1 under
the path limits V = min_i v_i / |dq_i|, A = min_i a_i / |dq_i|, J = min_i j_i / |dq_i|.  Every joint
then respects its own velocity, acceleration and jerk limit exactly, all joints start and stop
together, and the move is time-optimal among straight-line synchronised moves.  Its duration is at
least the slowest joint's own minimal time, and equal to it when that joint is the binding one for
all three limits.  (Scaling the slowest joint's profile to the other joints, as sometimes done, can
break their limits when the binding joint differs per limit; the path-limit form cannot.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexrobot_common.errors import UserError

_LIMIT_RTOL = 1e-9  # check_limits tolerance for round-off in the closed forms


# ----------------------------------------------------------------------------- single-axis double-S
def double_s_phases(h, v_max, a_max, j_max):
    """Phase durations (T_j, T_a, T_v) of the rest-to-rest double-S over distance h >= 0.

    Vectorised over broadcastable inputs.  T_j: jerk phase, T_a: acceleration phase (includes both
    jerk phases), T_v: constant-velocity phase; deceleration mirrors acceleration, T = 2 T_a + T_v.
    Biagiotti & Melchiorri sec. 3.4: case 1 (v_max reached) and case 2 (not reached), each with
    a_max reached or not.
    """
    h, v, a, j = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (h, v_max, a_max, j_max)))
    # case 1: v_max reached; a_max reached iff v j >= a^2
    a_reached = v * j >= a * a
    tj1 = np.where(a_reached, a / j, np.sqrt(v / j))
    ta1 = np.where(a_reached, tj1 + v / a, 2 * tj1)
    with np.errstate(divide="ignore", invalid="ignore"):
        tv1 = h / v - ta1
    case1 = tv1 >= 0
    # case 2: v_max not reached (T_v = 0); a_max reached iff h >= 2 a^3 / j^2
    a2 = h >= 2 * a**3 / j**2
    tj2 = np.where(a2, a / j, np.cbrt(h / (2 * j)))
    ta2 = np.where(a2, a / (2 * j) + np.sqrt((a / (2 * j)) ** 2 + h / a), 2 * tj2)
    tj = np.where(case1, tj1, tj2)
    ta = np.where(case1, ta1, ta2)
    tv = np.where(case1, tv1, 0.0)
    zero = h <= 0
    return (np.where(zero, 0.0, tj), np.where(zero, 0.0, ta), np.where(zero, 0.0, tv))


def double_s_time(h, v_max, a_max, j_max):
    """Minimal rest-to-rest time T = 2 T_a + T_v over distance |h| under (v, a, j) limits; vectorised."""
    _, ta, tv = double_s_phases(np.abs(np.asarray(h, dtype=float)), v_max, a_max, j_max)
    return 2 * ta + tv


def _double_s_eval(tau, tj, ta, tv, jerk):
    """Unit-distance double-S position, velocity, acceleration at local time tau (all arrays, same shape).

    B&M eq. (3.30): acceleration phase in closed form, deceleration by the mirror s(t) = 1 - s(T - t).
    """
    T = 2 * ta + tv
    tau = np.clip(tau, 0.0, T)
    a_lim = jerk * tj
    v_lim = a_lim * (ta - tj)
    decel = tau > ta + tv
    u = np.where(decel, T - tau, tau)
    # acceleration phase pieces (3.30a): jerk up, constant a, jerk down; then constant v (3.30b)
    p1 = u < tj
    p2 = (u >= tj) & (u < ta - tj)
    p3 = (u >= ta - tj) & (u < ta)
    r = ta - u
    s = np.select([p1, p2, p3], [jerk * u**3 / 6, a_lim / 6 * (3 * u**2 - 3 * tj * u + tj**2),
                                 v_lim * ta / 2 - v_lim * r + jerk * r**3 / 6],
                  v_lim * ta / 2 + v_lim * (u - ta))
    sd = np.select([p1, p2, p3], [jerk * u**2 / 2, a_lim * (u - tj / 2), v_lim - jerk * r**2 / 2], v_lim)
    sdd = np.select([p1, p2, p3], [jerk * u, a_lim, jerk * r], 0.0)
    s = np.where(decel, 1.0 - s, s)
    sdd = np.where(decel, -sdd, sdd)
    done = T <= 0  # zero-length move: already there
    return np.where(done, 1.0, s), np.where(done, 0.0, sd), np.where(done, 0.0, sdd)


# ----------------------------------------------------------------------------- input validation
def _as_finite(name: str, value, *, ndim: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise UserError(f"{name} = {value!r} must be a number or a (rectangular) list of numbers") from None
    if ndim is not None and arr.ndim != ndim:
        raise UserError(f"{name} must be {'a number' if ndim == 0 else f'a {ndim}-d list'}, got shape {arr.shape}")
    if arr.ndim == 0 and not np.isfinite(arr):
        raise UserError(f"{name} = {float(arr)} is not finite")
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        idx = "".join(f"[{i}]" for i in bad[0])
        raise UserError(f"{name}{idx} = {arr[tuple(bad[0])]} is not finite")
    return arr


def _per_joint(name: str, value, nj: int) -> np.ndarray:
    arr = _as_finite(name, value)
    if arr.ndim == 0:
        arr = np.full(nj, float(arr))
    if arr.shape != (nj,):
        raise UserError(f"{name} has {arr.size} entries, expected 1 or {nj} (one per joint)")
    bad = np.flatnonzero(arr <= 0)
    if bad.size:
        raise UserError(f"{name}[{bad[0]}] = {arr[bad[0]]:g} must be > 0")
    return arr


def _validate_waypoints(waypoints_rad, where: str) -> np.ndarray:
    wp = _as_finite(f"{where}.waypoints", waypoints_rad)
    if wp.ndim == 1:
        raise UserError(f"{where}.waypoints must be a list of joint vectors (K x n_joints), got a flat list")
    if wp.ndim != 2 or wp.shape[1] == 0:
        raise UserError(f"{where}.waypoints must be a K x n_joints list, got shape {wp.shape}")
    if wp.shape[0] < 2:
        raise UserError(f"{where}.waypoints has {wp.shape[0]} waypoint(s), needs at least 2")
    return wp


# ----------------------------------------------------------------------------- the trajectory
class WaypointCycle:
    """What every waypoint load case shares (double-S and time-optimal): move k goes from
    waypoints_rad[k] to waypoints_rad[(k + 1) % K] starting at segment_start_s[k] of each cycle,
    then dwells; outside [0, t_task_s] the robot rests at waypoints_rad[0]."""

    @property
    def n_joints(self) -> int:
        return self.waypoints_rad.shape[1]

    @property
    def deltas_rad(self) -> np.ndarray:
        """(K, nj) joint displacement of each move."""
        return np.roll(self.waypoints_rad, -1, axis=0) - self.waypoints_rad

    @property
    def cycle_end_s(self) -> list[float]:
        return [(c + 1) * self.t_cycle_s for c in range(self.cycles)]

    def local_time(self, t_s):
        """(t, k, u) for times t_s (any shape): the move k of each time and the time u since its start."""
        t = np.asarray(t_s, dtype=float)
        tc = np.clip(t, 0.0, self.t_task_s)
        tm = tc - np.floor(tc / self.t_cycle_s) * self.t_cycle_s
        tm = np.where(tc >= self.t_task_s, 0.0, tm)  # the task ends at rest at q_0, like a cycle start
        k = np.clip(np.searchsorted(self.segment_start_s, tm, side="right") - 1, 0, len(self.segment_start_s) - 1)
        return t, k, tm - self.segment_start_s[k]


@dataclass
class Trajectory(WaypointCycle):
    """Cyclic pick-and-place trajectory; build it with `plan_pick_and_place`.

    Move k goes from waypoints_rad[k] to waypoints_rad[(k + 1) % K] during
    [segment_start_s[k], segment_start_s[k] + segment_times_s[k]] of each cycle, then dwells
    dwell_s[(k + 1) % K] there.  Outside [0, t_task_s] the robot rests at waypoints_rad[0].
    """

    waypoints_rad: np.ndarray  # (K, nj)
    dwell_s: np.ndarray  # (K,) dwell at waypoint k after arriving there
    cycles: int
    t_cycle_s: float
    t_task_s: float  # cycles * t_cycle_s
    segment_times_s: np.ndarray  # (K,) move durations
    segment_start_s: np.ndarray  # (K,) move start times within a cycle
    phases_s: np.ndarray  # (K, 3) unit-distance double-S (T_j, T_a, T_v) per move
    path_jerk: np.ndarray  # (K,) unit-distance jerk J of each move (1/s^3)

    def sample(self, t_s):
        """Desired joint position, velocity, acceleration at times t_s (any shape S): each S + (nj,)."""
        _, k, u = self.local_time(t_s)
        tj, ta, tv = (self.phases_s[k, i] for i in range(3))
        s, sd, sdd = _double_s_eval(u, tj, ta, tv, self.path_jerk[k])
        d = self.deltas_rad[k]
        return (self.waypoints_rad[k] + d * s[..., None], d * sd[..., None], d * sdd[..., None])

    def jerk(self, t_s):
        """Desired joint jerk (piecewise constant; at a phase switch the value after it is returned)."""
        t, k, u = self.local_time(t_s)
        tj, ta, tv = (self.phases_s[k, i] for i in range(3))
        T = 2 * ta + tv
        sign = np.select([u < tj, u < ta - tj, u < ta, u < ta + tv, u < ta + tv + tj, u < T - tj, u < T],
                         [1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0], 0.0)
        inside = (t >= 0) & (t < self.t_task_s)
        return self.deltas_rad[k] * (np.where(inside, sign, 0.0) * self.path_jerk[k])[..., None]

    def peaks(self) -> dict[str, np.ndarray]:
        """Exact per-joint peaks (nj,) of |dq|, |ddq|, |dddq| over the task (rad/s, rad/s^2, rad/s^3)."""
        tj, ta, _ = self.phases_s.T
        a_lim = self.path_jerk * tj
        v_lim = a_lim * (ta - tj)
        d = np.abs(self.deltas_rad)
        return {"velocity": (d * v_lim[:, None]).max(axis=0),
                "acceleration": (d * a_lim[:, None]).max(axis=0),
                "jerk": (d * self.path_jerk[:, None]).max(axis=0)}


def segment_times(waypoints_rad, v_max, a_max, j_max, *, where: str = "trajectory") -> np.ndarray:
    """Synchronised move durations (K,) of the cycle q_0 -> q_1 -> ... -> q_{K-1} -> q_0."""
    return _plan_moves(waypoints_rad, v_max, a_max, j_max, where)[2]


def _plan_moves(waypoints_rad, v_max, a_max, j_max, where):
    wp = _validate_waypoints(waypoints_rad, where)
    nj = wp.shape[1]
    v = _per_joint(f"{where}.v_max", v_max, nj)
    a = _per_joint(f"{where}.a_max", a_max, nj)
    j = _per_joint(f"{where}.j_max", j_max, nj)
    d = np.abs(np.roll(wp, -1, axis=0) - wp)  # (K, nj)
    moving = d > 0
    with np.errstate(divide="ignore"):
        # path limits of the unit-distance parameter: the tightest joint per limit
        V = np.where(moving, v / np.where(moving, d, 1.0), np.inf).min(axis=1)
        A = np.where(moving, a / np.where(moving, d, 1.0), np.inf).min(axis=1)
        J = np.where(moving, j / np.where(moving, d, 1.0), np.inf).min(axis=1)
    still = ~moving.any(axis=1)
    V, A, J = (np.where(still, 1.0, x) for x in (V, A, J))  # placeholders; length-0 moves take no time
    tj, ta, tv = double_s_phases(np.where(still, 0.0, 1.0), V, A, J)
    phases = np.stack([tj, ta, tv], axis=1)
    return wp, phases, 2 * ta + tv, np.where(still, 0.0, J)


def plan_pick_and_place(waypoints_rad, v_max, a_max, j_max, dwell_s, cycles: int = 1, *,
                        where: str = "trajectory") -> Trajectory:
    """Plan the cyclic pick-and-place trajectory (see module doc).

    waypoints_rad: (K, nj), K >= 2.  v_max, a_max, j_max: per-joint limits (scalar or (nj,), > 0).
    dwell_s: dwell at each waypoint, scalar or (K,) (entry k at waypoint k; entry 0 ends the cycle).
    `where` is the key path used in error messages.
    """
    wp, phases, T, J = _plan_moves(waypoints_rad, v_max, a_max, j_max, where)
    K = wp.shape[0]
    dw = _as_finite(f"{where}.dwell", dwell_s)
    if dw.ndim == 0:
        dw = np.full(K, float(dw))
    if dw.shape != (K,):
        raise UserError(f"{where}.dwell has {dw.size} entries, expected 1 or {K} (one per waypoint)")
    if (dw < 0).any():
        k = int(np.flatnonzero(dw < 0)[0])
        raise UserError(f"{where}.dwell[{k}] = {dw[k]:g} s must be >= 0")
    if isinstance(cycles, bool) or not isinstance(cycles, int | np.integer) or cycles < 1:
        raise UserError(f"{where}.cycles = {cycles!r} must be an integer >= 1")
    dwell_after = np.roll(dw, -1)  # move k ends at waypoint k+1
    start = np.concatenate([[0.0], np.cumsum(T + dwell_after)[:-1]])
    t_cycle = float(np.sum(T + dwell_after))
    if t_cycle <= 0:
        raise UserError(f"{where}: all waypoints coincide and the dwell is 0, the cycle has no duration")
    return Trajectory(waypoints_rad=wp, dwell_s=dw, cycles=int(cycles), t_cycle_s=t_cycle,
                      t_task_s=int(cycles) * t_cycle, segment_times_s=T, segment_start_s=start,
                      phases_s=phases, path_jerk=J)


def check_limits(traj: Trajectory, v_max, a_max, j_max, *, joint_names=None, where: str = "trajectory") -> dict:
    """Raise UserError naming the joint and limit if the trajectory exceeds any limit; return the peaks."""
    nj = traj.n_joints
    names = list(joint_names) if joint_names is not None else [f"joint {i}" for i in range(nj)]
    peaks = traj.peaks()
    for key, lim, unit in (("velocity", v_max, "rad/s"), ("acceleration", a_max, "rad/s^2"),
                           ("jerk", j_max, "rad/s^3")):
        limit = _per_joint(f"{where}.{key[0]}_max", lim, nj)
        over = np.flatnonzero(peaks[key] > limit * (1 + _LIMIT_RTOL))
        if over.size:
            i = int(over[0])
            raise UserError(f"{where}: {names[i]} {key} {peaks[key][i]:.6g} {unit} exceeds the limit "
                            f"{where}.{key[0]}_max = {limit[i]:.6g} {unit}")
    return peaks


_SPEC_KEYS = ("waypoints", "v_max", "a_max", "j_max", "dwell", "cycles", "kind")
KIND = "double_s"       # trajectory.kind of this module's load case (the default kind)


def plan_from_spec(spec: dict, *, cycles: int | None = None, where: str = "trajectory") -> Trajectory:
    """Plan from a YAML mapping {kind: double_s, waypoints: [[rad, ...], ...], v_max, a_max, j_max, dwell (s), cycles}.

    `cycles` overrides spec['cycles'] (default 1).
    """
    if not isinstance(spec, dict):
        raise UserError(f"{where} must be a mapping with keys {', '.join(_SPEC_KEYS)}")
    for key in spec:
        if key not in _SPEC_KEYS:
            raise UserError(f"{where}.{key} is not a trajectory key (allowed: {', '.join(_SPEC_KEYS)})")
    for key in _SPEC_KEYS[:4]:
        if key not in spec:
            raise UserError(f"{where}.{key} is missing")
    if spec.get("kind", KIND) != KIND:
        raise UserError(f"{where}.kind = {spec['kind']!r} is not {KIND!r} (flexrobot_sim.load_case plans every kind)")
    n = spec.get("cycles", 1) if cycles is None else cycles
    return plan_pick_and_place(spec["waypoints"], spec["v_max"], spec["a_max"], spec["j_max"],
                               spec.get("dwell", 0.0), n, where=where)


__all__ = ["Trajectory", "check_limits", "double_s_phases", "double_s_time", "plan_from_spec",
           "plan_pick_and_place", "segment_times"]
