"""Load-case simulation (paper section 3.3): the PD-controlled elastic robot on its representative
trajectory, sampled at a fixed rate, with end-effector error, section loads and root stresses.

`simulate(robot)` runs the whole task (all cycles); `stream(robot)` yields consecutive chunks with
continued state (concatenating them gives simulate()'s arrays).  The start is the static
equilibrium under gravity at q_d(0) (simulation.static_start), so J_osc measures the motion's
oscillation and sag, not a drop from an undeformed start.

J_osc = max_t |r_E,d(t) - r_E(t)|, with r_E,d the rigid-robot end effector at q_d(t) (paper sec. 3.2);
every run also carries the other criteria of sec. 3.2 (criteria.py: orientation error, RMS, residual
vibration and settling time in the dwells, elastic deflection) as SimResult.criteria.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import root

from flexrobot_common.errors import UserError

from . import criteria as _criteria
from . import run_checks
from .dynamics.control import PDGains, feedforward, pd_torque
from .dynamics.gearbox import gear_torque
from .dynamics.integrate import (
    NEWTON_FAILED,
    OK,
    IntegrationError,
    genalpha_coefficients,
    genalpha_run,
)
from .dynamics.model import build_model, mass_and_rhs
from .dynamics.rigid_robot import gravity_torques, rigid_end_effector_pose_series
from .dynamics.solver_interface import GenAlphaSettings, Reference, StepState, Tangent
from .dynamics.stress import LOAD_NAMES, root_loads_series, stresses
from .dynamics.subsystem_dynamics import resolved_dynamics, select_forward_dynamics
from .kernels import cold_notice


class SimulationError(UserError, IntegrationError):
    """The simulation of this robot failed (diverged, no static start): a consequence of its
    description, so the CLI reports it as one line with exit code 2 (still an IntegrationError)."""


@dataclass
class SimResult:
    t_s: np.ndarray
    joint_names: list[str]
    q_M_rad: np.ndarray
    dq_M_rad_s: np.ndarray
    q_A_rad: np.ndarray
    dq_A_rad_s: np.ndarray
    q_d_rad: np.ndarray
    dq_d_rad_s: np.ndarray
    ddq_d_rad_s2: np.ndarray
    tau_motor_nm: np.ndarray
    tau_gear_nm: np.ndarray
    elastic_names: list[str]
    q_e: np.ndarray
    dq_e: np.ndarray
    ee_desired_m: np.ndarray
    ee_actual_m: np.ndarray
    ee_error_m: np.ndarray
    section_load_names: list[str]
    section_loads: np.ndarray
    stress_point_names: list[str]
    sigma_pa: np.ndarray
    tau_pa: np.ndarray
    point_materials: dict[str, str]
    mass_kg: float
    J_osc_m: float
    t_task_s: float
    cycle_end_s: list[float]
    robot_yaml: str
    ddq_rad: np.ndarray | None = field(default=None, repr=False)   # (n, n_q) accelerations (extra)
    ee_rot_error_rad: np.ndarray | None = field(default=None, repr=False)  # (n,) angle of R_d^T R_a
    ee_elastic_m: np.ndarray | None = field(default=None, repr=False)      # (n, 3) r_E - r_E,rigid(q_A)
    dwell_windows_s: list | None = None     # [(t_stop, t_next_start)] of the task's dwells after a move
    dwell_rest_error_m: list | None = None  # per dwell: Delta r_E at rest (static equilibrium), or None
    criteria: _criteria.Criteria | None = None   # sec. 3.2 criteria of these samples (criteria.py)

    def peak_stresses_pa(self) -> dict[str, tuple[float, float]]:
        """Point -> (max |sigma|, max |tau|) in Pa."""
        return {p: (float(np.abs(self.sigma_pa[:, i]).max(initial=0.0)),
                    float(np.abs(self.tau_pa[:, i]).max(initial=0.0)))
                for i, p in enumerate(self.stress_point_names)}


class Simulator:
    """Stateful stepper of one robot on its (periodic) load case; used by simulate() and stream()."""

    def __init__(self, robot, *, rate_hz: float = 1000.0, cycles: int | None = 1,
                 settle_tol_m: float = _criteria.DEFAULT_SETTLE_TOL_M):
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz = {rate_hz!r} must be a positive number")
        self.settle_tol_m = _criteria.check_settle_tol(settle_tol_m, "settle_tol_m")
        # a cold numba cache (edited kernel source): say so before compiling
        cold_notice(dynamics=resolved_dynamics(robot.sim.dynamics, len(robot.links)))
        self.robot = robot
        try:
            self.model = build_model(robot)
        except np.linalg.LinAlgError as exc:   # e.g. a Ritz basis whose mass matrix lost its digits
            raise SimulationError(f"the model of this robot is numerically singular ({exc}); use fewer shape "
                                  f"functions or simulation.shape_functions.kind: eigen") from None
        self.gains = PDGains.from_robot(robot)
        # cycles > 1 (or endless): a file trajectory must be periodic, load_case checks it
        self.traj = robot.trajectory(cycles=1 if cycles == 1 else max(2, cycles or 2))
        # the motors must at least hold the arm at the start pose (else it falls through its limits)
        run_checks.check_gravity_hold(robot, gravity_torques(self.traj.waypoints_rad[0].astype(float),
                                                             self.model.data))
        self.cycles = cycles
        self.rate_hz = float(rate_hz)
        self.substeps = robot.sim.substeps
        self.h = 1.0 / (self.rate_hz * self.substeps)
        self.am, self.af, self.beta, self.gamma = genalpha_coefficients(robot.sim.rho_inf)
        self.presc = np.array([j.prescribed for j in robot.joints], dtype=np.bool_)
        self.dynamics = robot.sim.dynamics
        self.Kt, self.Ct = self._tangent()
        # the steppers' named inputs (dynamics/solver_interface.py), built once by keyword
        self.tangent = Tangent(K=self.Kt, C=self.Ct)
        self.settings = GenAlphaSettings(h_s=self.h, out_every=self.substeps, alpha_m=self.am, alpha_f=self.af,
                                         beta=self.beta, gamma=self.gamma, newton_tol=robot.sim.newton_tol,
                                         max_newton=robot.sim.max_newton)
        self.t_cycle_s = float(self.traj.t_cycle_s)
        self.t_task_s = self.t_cycle_s * (cycles if cycles is not None else 1)
        self.n_total = None if cycles is None else int(math.ceil(self.t_task_s * self.rate_hz - 1e-9)) + 1
        tr = self.traj
        self.dwell_windows_s, self.dwell_rest_error_m = [], None
        if all(hasattr(tr, a) for a in ("segment_start_s", "segment_times_s", "dwell_s")):
            # moves and dwells of a planned pick-and-place (a load case read from a file has none)
            windows, waypoint = _criteria.dwell_windows(tr.segment_start_s, tr.segment_times_s, tr.dwell_s,
                                                        tr.t_cycle_s, cycles if cycles is not None else 1)
            self.dwell_windows_s = [tuple(map(float, w)) for w in windows]
            self.dwell_rest_error_m = self._rest_errors(waypoint)
        self.k_out = 0           # index of the next sample to emit
        self.robot_yaml = robot.to_yaml()
        self._state = None

    # -- set-up -----------------------------------------------------------------------------
    def _tangent(self):
        """Constant stiffness and damping of the iteration matrix (gears, PD, K_el, D_el)."""
        D = self.model.data
        nj, n = D.nj, D.n
        K = np.zeros((n, n))
        C = np.zeros((n, n))
        for j in range(nj):
            for (a, b, s) in ((j, j, 1), (nj + j, nj + j, 1), (j, nj + j, -1), (nj + j, j, -1)):
                K[a, b] += s * D.c[j]
                C[a, b] += s * D.d[j]
            K[j, j] += self.gains.kp[j]
            C[j, j] += self.gains.kd[j]
        K[2 * nj:, 2 * nj:] = D.K_el
        C[2 * nj:, 2 * nj:] = D.D_el
        return K, C

    def _rest_errors(self, waypoint) -> list | None:
        """Delta r_E of the static equilibrium at each dwell's waypoint: the value the error settles
        to (t_settle's band is about it); None when an equilibrium is not found (the band is then
        about each dwell's last sample, criteria.settling_times)."""
        m = self.model
        wps = np.unique(waypoint)
        rest = {}
        for k in wps:
            q_d = self.traj.waypoints_rad[k].astype(float)
            try:
                q = self.static_equilibrium(q_d)
            except SimulationError:
                return None
            rest[int(k)] = (rigid_end_effector_pose_series(q_d, m.data)[0]
                            - m.end_effector_series(q[None, :]))[0].tolist()
        return [rest[int(k)] for k in waypoint]

    def _stepper(self):
        """The generalized-alpha stepper of the chosen forward dynamics (simulation.dynamics):
        the direct form here, or the O(n) recursion of subsystem_dynamics (same signature)."""
        if self.dynamics == "direct":
            return genalpha_run
        return select_forward_dynamics(self.model, self.dynamics).genalpha_run

    def desired(self, t_s):
        """q_d, dq_d, ddq_d at times t_s (n,) -> each (n, nj); the cycle repeats with period t_cycle."""
        t = np.asarray(t_s, float)
        tm = np.mod(t, self.t_cycle_s)
        if self.cycles == 1 and getattr(self.traj, "kind", "") == "file":
            # a recorded motion need not end where it starts: after its end it rests at its end pose
            tm = np.where(t >= self.t_cycle_s, self.t_cycle_s, tm)
        return self.traj.sample(tm)

    def static_equilibrium(self, q_d) -> np.ndarray:
        """State q with dq = 0 in equilibrium under gravity and the PD law holding q_d (motors
        pulled by kp, gravity feed-forward), found by Newton with a finite-difference Jacobian."""
        D = self.model.data
        nj = D.nj
        ff = feedforward(self.model, self.gains, q_d[None, :])[0]
        free = np.ones(D.n, bool)
        free[:nj][self.presc] = False
        free[nj:2 * nj][self.presc] = False
        q0 = self.model.rigid_state(q_d)
        zeros = np.zeros(D.n)

        def residual(x):
            q = q0.copy()
            q[free] = x
            tau = pd_torque(q[:nj], zeros[:nj], q_d, zeros[:nj], ff, self.gains.kp, self.gains.kd,
                            self.gains.tau_max)
            _, rhs = mass_and_rhs(q, zeros, tau, D)
            return rhs[free]

        # Newton with the constant tangent (gears, PD, K_el): converges in a few cheap steps, the
        # neglected gravity stiffness only slows it down; scipy's root as the fallback
        K = self.Kt[np.ix_(free, free)]
        x = q0[free].copy()
        r0 = residual(x)
        scale = max(1.0, float(np.abs(r0).max()))
        for _ in range(60):
            r = residual(x)
            if np.abs(r).max() <= 1e-11 * scale:
                break
            x = x + np.linalg.solve(K, r)
        else:
            sol = root(residual, x, method="hybr", options={"xtol": 1e-13})
            left = np.abs(residual(sol.x))
            if not left.max() <= 1e-8 * scale:
                # name the worst coordinate and the residual: root's own message may say "converged"
                # (its step tolerance) while the forces do not balance
                names = [nm for nm, f in zip(self.model.coordinate_names(), free, strict=True) if f]
                k = int(np.nanargmax(np.where(np.isfinite(left), left, np.inf)))
                raise SimulationError(
                    f"no static equilibrium at the start pose q_d(0) = {np.round(q_d, 6).tolist()} rad: the "
                    f"generalized force on {names[k]} stays at {left[k]:.3g} (tolerance {1e-8 * scale:.3g}); "
                    f"check the gains, gear stiffness and torque limits, or set simulation.static_start: false")
            x = sol.x
        q = q0.copy()
        q[free] = x
        return q

    def initial_state(self):
        D = self.model.data
        qd, dqd, ddqd = (x[0] for x in self.desired(np.array([0.0])))
        if self.robot.sim.static_start:
            q = self.static_equilibrium(qd)
        else:
            q = self.model.rigid_state(qd)
        v = np.zeros(D.n)
        v[:D.nj] = dqd
        v[D.nj:2 * D.nj] = dqd
        ff = feedforward(self.model, self.gains, qd[None, :])[0]
        acc = self._accelerations(q, v, qd, dqd, ddqd, ff)
        return q, v, acc.copy(), acc.copy()

    def _accelerations(self, q, v, qd, dqd, ddqd, ff):
        """ddq at (q, v) under the PD law, prescribed joints following ddq_d: integrate.first_order_rhs's
        second half, from the kernels every simulation compiles (mass_and_rhs, pd_torque) and numpy, so
        the simulate path does not compile first_order_rhs (issue 17: Radau's right-hand side only)."""
        D = self.model.data
        nj = D.nj
        q = q.copy()
        v = v.copy()
        p = np.flatnonzero(self.presc)
        q[p] = q[nj + p] = qd[p]
        v[p] = v[nj + p] = dqd[p]
        tau = pd_torque(q[:nj], v[:nj], qd, dqd, ff, self.gains.kp, self.gains.kd, self.gains.tau_max)
        M, rhs = mass_and_rhs(q, v, tau, D)
        if p.size == 0:
            return np.linalg.solve(M, rhs)
        acc = np.zeros(D.n)
        acc[p] = acc[nj + p] = ddqd[p]
        free = np.ones(D.n, bool)
        free[p] = free[nj + p] = False
        acc[free] = np.linalg.solve(M[np.ix_(free, free)], (rhs - M @ acc)[free])
        return acc

    # -- stepping ---------------------------------------------------------------------------
    def advance(self, n_samples: int):
        """Next n_samples output samples: (t, Q, V, ACC, TAU, QD, DQD, DDQD)."""
        D = self.model.data
        rate = self.rate_hz
        if self.n_total is not None:
            n_samples = min(n_samples, self.n_total - self.k_out)
        if n_samples <= 0:
            return None
        k0 = self.k_out
        t_out = (k0 + np.arange(n_samples)) / rate
        Q, V, ACC, TAU = (np.zeros((n_samples, D.n)), np.zeros((n_samples, D.n)),
                          np.zeros((n_samples, D.n)), np.zeros((n_samples, D.nj)))
        DES = [np.zeros((n_samples, D.nj)) for _ in range(3)]       # q_d, dq_d, ddq_d at t_out
        start = 0
        if self._state is None:
            q, v, a, acc = self.initial_state()
            Q[0], V[0], ACC[0] = q, v, acc
            for out, x in zip(DES, self.desired(t_out[:1]), strict=True):
                out[0] = x[0]
            qd0, dqd0 = DES[0][0], DES[1][0]
            ff0 = feedforward(self.model, self.gains, qd0[None, :])[0]
            TAU[0] = pd_torque(q[:D.nj], v[:D.nj], qd0, dqd0, ff0, self.gains.kp, self.gains.kd, self.gains.tau_max)
            self._state = (q, v, a, acc)
            start = 1
        n_new = n_samples - start
        if n_new > 0:
            q, v, a, acc = self._state
            ns = n_new * self.substeps
            # step times t_{k+1} of the integrator grid
            t_last = (k0 + start - 1) / rate
            # step times from integer step indices, so that chunked runs see identical times; the
            # step ending output sample m is m * substeps, at m / rate exactly like t_out
            k_steps = (k0 + start - 1) * self.substeps + np.arange(ns) + 1
            t_steps = k_steps / self.substeps / rate
            QD, DQD, DDQD = self.desired(t_steps)
            for out, x in zip(DES, (QD, DQD, DDQD), strict=True):
                out[start:] = x[self.substeps - 1::self.substeps]
            FF = feedforward(self.model, self.gains, QD)
            ref = Reference(q_d=QD, dq_d=DQD, ddq_d=DDQD, tau_ff=FF, prescribed=self.presc)
            out = self._stepper()(D, StepState(q=q, v=v, a=a, acc=acc), ref, self.gains.controller(),
                                  self.tangent, self.settings)
            Qn, Vn, An, Tn = out.Q, out.V, out.ACC, out.TAU
            q, v, a, acc = out.q, out.v, out.a, out.acc
            status, k_fail, worst = out.status, out.k_fail, out.worst
            if status != OK:
                t_fail = t_last + (k_fail + 1) * self.h
                names = self.model.coordinate_names()
                what = "Newton did not converge" if status == NEWTON_FAILED else "state is not finite"
                raise SimulationError(
                    f"the simulation diverged at t = {t_fail:.6f} s ({what}, step {self.h:g} s): "
                    f"diverging state {names[worst]} = {q[worst]:.6g}; raise simulation.substeps or "
                    f"check the gains and stiffnesses")
            Q[start:], V[start:], ACC[start:], TAU[start:] = Qn, Vn, An, Tn
            self._state = (q, v, a, acc)
        self.k_out += n_samples
        return (t_out, Q, V, ACC, TAU, *DES)

    def result(self, raw, *, t_task_s: float, cycle_end_s: list[float]) -> SimResult:
        """Assemble a SimResult from advance()'s arrays (EE, section loads, stresses)."""
        t, Q, V, ACC, TAU, QD, DQD, DDQD = raw
        m = self.model
        D = m.data
        nj = D.nj
        if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(V))):
            bad = int(np.argwhere(~np.isfinite(Q).all(axis=1) | ~np.isfinite(V).all(axis=1))[0, 0])
            col = int(np.argwhere(~np.isfinite(Q[bad]) | ~np.isfinite(V[bad]))[0, 0])
            raise SimulationError(f"the simulation diverged at t = {t[bad]:.6f} s: non-finite state "
                                  f"{self.model.coordinate_names()[col]}")
        # the actual end-effector pose comes with the root loads (one walk per sample)
        loads, ee_a, R_a = root_loads_series(np.ascontiguousarray(Q), np.ascontiguousarray(V),
                                             np.ascontiguousarray(ACC), D)
        ee_d, R_d = rigid_end_effector_pose_series(QD, D)      # the desired path: undeformed at q_d
        err = ee_d - ee_a
        # orientation error and the deflection the structure causes (same q_A, q_e = 0), sec. 3.2
        rot_err = _criteria.rotation_angle_rad(R_d, R_a)
        ee_el = ee_a - rigid_end_effector_pose_series(Q[:, nj:2 * nj], D)[0]
        crit = _criteria.run_criteria(t, err, rot_err, ee_el, self.dwell_windows_s, self.settle_tol_m,
                                      self.dwell_rest_error_m)
        names, sig, tau, mats = stresses(self.robot, loads)
        load_names = [f"{lk.name}.root.{c}" for lk in self.robot.links for c in LOAD_NAMES]
        tau_gear = gear_torque(D.c, D.d, Q[:, :nj], Q[:, nj:2 * nj], V[:, :nj], V[:, nj:2 * nj])
        josc = float(np.linalg.norm(err, axis=1).max(initial=0.0))
        return SimResult(
            t_s=t, joint_names=list(m.joint_names),
            q_M_rad=Q[:, :nj].copy(), dq_M_rad_s=V[:, :nj].copy(),
            q_A_rad=Q[:, nj:2 * nj].copy(), dq_A_rad_s=V[:, nj:2 * nj].copy(),
            q_d_rad=QD, dq_d_rad_s=DQD, ddq_d_rad_s2=DDQD, tau_motor_nm=TAU, tau_gear_nm=tau_gear,
            elastic_names=list(m.elastic_names), q_e=Q[:, 2 * nj:].copy(), dq_e=V[:, 2 * nj:].copy(),
            ee_desired_m=ee_d, ee_actual_m=ee_a, ee_error_m=err,
            section_load_names=load_names, section_loads=loads.reshape(len(t), -1),
            stress_point_names=names, sigma_pa=sig, tau_pa=tau, point_materials=mats,
            mass_kg=float(self.robot.mass_kg), J_osc_m=josc, t_task_s=float(t_task_s),
            cycle_end_s=list(cycle_end_s), robot_yaml=self.robot_yaml, ddq_rad=ACC,
            ee_rot_error_rad=rot_err, ee_elastic_m=ee_el, dwell_windows_s=list(self.dwell_windows_s),
            dwell_rest_error_m=self.dwell_rest_error_m, criteria=crit)


def simulate(robot, *, cycles: int = 1, rate_hz: float = 1000.0,
             settle_tol_m: float = _criteria.DEFAULT_SETTLE_TOL_M) -> SimResult:
    """Simulate the whole task: `cycles` repetitions of the load-case cycle, samples at rate_hz
    from t = 0 to the end of the task (inclusive); settle_tol_m: the settling band of t_settle."""
    if isinstance(cycles, bool) or not isinstance(cycles, int) or cycles < 1:
        raise ValueError(f"cycles = {cycles!r} must be an integer >= 1")
    sim = Simulator(robot, rate_hz=rate_hz, cycles=cycles, settle_tol_m=settle_tol_m)
    _check_memory(sim)
    raw = sim.advance(sim.n_total)
    ends = [(c + 1) * sim.t_cycle_s for c in range(cycles)]
    result = sim.result(raw, t_task_s=sim.t_task_s, cycle_end_s=ends)
    run_checks.warn_saturation(result.joint_names, result.tau_motor_nm, sim.gains.tau_max)
    return result


def _check_memory(sim: Simulator) -> None:
    """Refuse, before allocating, a run whose whole arrays would not fit (run_checks.check_memory)."""
    D = sim.model.data
    n_links = len(sim.robot.links)
    run_checks.check_memory(sim.n_total, run_checks.floats_per_sample(D.n, D.nj, n_links, 8 * n_links,
                                                                      sim.substeps))


def stream(robot, *, chunk_s: float = 0.1, cycles: int | None = None, rate_hz: float = 1000.0,
           kept: bool = False, settle_tol_m: float = _criteria.DEFAULT_SETTLE_TOL_M) -> Iterator[SimResult]:
    """Consecutive chunks of about chunk_s each (cycles=None: forever).  Each chunk is a SimResult
    of its samples; J_osc_m and criteria are the chunk's own (concat_results recomputes them over
    the whole run), cycle_end_s the cycle ends inside the chunk,
    t_task_s the task duration (one cycle when endless). kept: the caller keeps every chunk (to
    concat_results them), so the whole run's memory is checked up front as in simulate()."""
    sim = Simulator(robot, rate_hz=rate_hz, cycles=cycles, settle_tol_m=settle_tol_m)
    if kept and cycles is not None:
        _check_memory(sim)
    per = max(1, int(round(chunk_s * sim.rate_hz)))
    while True:
        raw = sim.advance(per)
        if raw is None:
            return
        t = raw[0]
        lo, hi = t[0], t[-1] + 1.0 / sim.rate_hz        # the chunk owns [lo, hi)
        first = int(math.floor(lo / sim.t_cycle_s))
        ends = [(c + 1) * sim.t_cycle_s for c in range(max(first - 1, 0), int(hi / sim.t_cycle_s) + 1)]
        ends = [e for e in ends if lo <= e < hi and (cycles is None or e <= sim.t_task_s * (1 + 1e-12))]
        yield sim.result(raw, t_task_s=sim.t_task_s, cycle_end_s=ends)


def concat_results(chunks: list[SimResult]) -> SimResult:
    """One SimResult from consecutive stream() chunks: arrays joined along time, J_osc the chunks'
    maximum, cycle ends collected, criteria over the joined samples (stream() continues the state,
    so this is the whole run)."""
    first = chunks[0]
    joined = {f.name: np.concatenate([getattr(c, f.name) for c in chunks])
              for f in dataclasses.fields(first) if isinstance(getattr(first, f.name), np.ndarray)}
    out = dataclasses.replace(first, **joined, J_osc_m=max(c.J_osc_m for c in chunks),
                              cycle_end_s=[e for c in chunks for e in c.cycle_end_s])
    return with_criteria(out, first.criteria.settle_tol_m) if first.criteria is not None else out


def with_criteria(result: SimResult, settle_tol_m: float = _criteria.DEFAULT_SETTLE_TOL_M) -> SimResult:
    """The result with its criteria (re)computed from its own series (criteria.run_criteria),
    e.g. for another settling band without simulating again."""
    crit = _criteria.run_criteria(result.t_s, result.ee_error_m, result.ee_rot_error_rad, result.ee_elastic_m,
                                  result.dwell_windows_s or [], settle_tol_m, result.dwell_rest_error_m)
    return dataclasses.replace(result, criteria=crit)
