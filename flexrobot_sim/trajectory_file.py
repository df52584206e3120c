"""A user's own load case (`trajectory: {kind: file, path, topic, cycles}`): the joint motion read
from a CSV or an MCAP recording and made a smooth q_d(t).

CSV: header `t,q1,...,qn` (s, rad; q<i> is the robot's i-th joint, 1-based like --set), optional
`dq1..dqn` (rad/s) and `ddq1..ddqn` (rad/s^2), all of a family or none.  MCAP (rosbag2): the
messages of one topic, `sensor_msgs/msg/JointState` (stamp, name, position, velocity) or
`trajectory_msgs/msg/JointTrajectory` (stamp + time_from_start of each point, positions,
velocities, accelerations), matched to the robot's joints by name; default topic: the
flexrobot desired joints of a `flexrobot simulate -o` recording, else /joint_states.

Interpolant (scipy): with velocities (and accelerations) the piecewise Hermite polynomial through
(q, dq[, ddq]) at every sample (scipy BPoly.from_derivatives, cubic or quintic), else the cubic
spline with clamped ends, dq = 0 at the first and last sample (a recorded task starts and ends at
rest).  Time starts at the first sample (t - t_0).  The simulation evaluates it at its own step
times (the resampling); the joint limits are checked there and at every given sample.  `cycles`
repeats the file, which must then end where it starts (|q(end) - q(0)| <= PERIODIC_TOL_RAD).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import BPoly, CubicSpline

from flexrobot_common import cdr, topics
from flexrobot_common.errors import UserError
from flexrobot_common.mcap_reader import read_mcap
from flexrobot_common.user_file import MAX_TABLE_BYTES, read_user_text

PERIODIC_TOL_RAD = 1e-6
REST_TOL_RAD = 1e-12            # samples this close are at rest (a dwell of a planned load case)
LIMIT_RTOL = 1e-9
MIN_SAMPLES = 2
SPEC_KEYS = ("kind", "path", "topic", "cycles")
JOINT_STATE = "sensor_msgs/msg/JointState"
JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"


@dataclass
class JointSamples:
    """Samples of a joint motion: t (n,) s from 0, q (n, nj) rad, optional dq, ddq (n, nj)."""

    t_s: np.ndarray
    q_rad: np.ndarray
    dq_rad_s: np.ndarray | None
    ddq_rad_s2: np.ndarray | None
    source: str


# ----------------------------------------------------------------------------- checks
def _check_samples(s: JointSamples, names) -> JointSamples:
    t = s.t_s
    if t.size < MIN_SAMPLES:
        raise UserError(f"{s.source}: {t.size} sample(s), a trajectory needs at least {MIN_SAMPLES}")
    for label, arr in (("t", t[:, None]), ("q", s.q_rad), ("dq", s.dq_rad_s), ("ddq", s.ddq_rad_s2)):
        if arr is None:
            continue
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            k, i = bad[0]
            what = "t" if label == "t" else f"{label} of {names[i]}"
            raise UserError(f"{s.source}: sample {k + 1} (t = {t[k]!r} s): {what} is {arr[k, i]} (must be finite)")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise UserError(f"{s.source}: time goes back or repeats at sample {k + 1}: t = {t[k]!r} s after "
                        f"{t[k - 1]!r} s (times must increase strictly)")
    return JointSamples(t - t[0], s.q_rad, s.dq_rad_s, s.ddq_rad_s2, s.source)


# ----------------------------------------------------------------------------- CSV
def read_trajectory_csv(path, joint_names) -> JointSamples:
    """JointSamples from a CSV `t,q1..qn[,dq1..dqn][,ddq1..ddqn]` (module doc)."""
    p = Path(path)
    nj = len(joint_names)
    text = read_user_text(p, "trajectory CSV", max_bytes=MAX_TABLE_BYTES, encoding="utf-8-sig")
    lines = text.splitlines()
    if not text.strip():
        raise UserError(f"{p} is empty (expected the header t,q1,...,q{nj} and data lines)")
    header = [h.strip() for h in next(csv.reader([lines[0]]))]
    families = {f: [f"{f}{i + 1}" for i in range(nj)] for f in ("q", "dq", "ddq")}
    known = {"t", *families["q"], *families["dq"], *families["ddq"]}
    for col in header:
        if col not in known:
            raise UserError(f"{p}: unknown column {col!r} (expected t, q1..q{nj}, optional dq1..dq{nj}, "
                            f"ddq1..ddq{nj}; the robot has {nj} joints: {', '.join(joint_names)})")
    if len(set(header)) != len(header):
        raise UserError(f"{p}: a column appears twice in the header {','.join(header)}")
    for col in ["t", *families["q"]]:
        if col not in header:
            joint = "" if col == "t" else f" (joint {joint_names[int(col[1:]) - 1]})"
            raise UserError(f"{p}: header lacks column {col!r}{joint}; expected t,q1,...,q{nj}")
    for fam in ("dq", "ddq"):
        have = [c for c in families[fam] if c in header]
        if have and len(have) != nj:
            missing = next(c for c in families[fam] if c not in header)
            raise UserError(f"{p}: header has {fam} columns but lacks {missing!r} (give all {nj} or none)")
    if "ddq1" in header and "dq1" not in header:
        raise UserError(f"{p}: ddq columns need the dq columns too")
    rows = []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != len(header):
            raise UserError(f"{p}: line {lineno} has {len(cells)} cells, the header {len(header)}")
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            bad = next(c for c in cells if not _is_float(c))
            raise UserError(f"{p}: line {lineno}: {bad.strip()!r} is not a number") from None
    if not rows:
        raise UserError(f"{p} has a header but no data lines")
    data = np.array(rows, dtype=float)
    col = {c: i for i, c in enumerate(header)}

    def fam(name):
        return data[:, [col[c] for c in families[name]]] if families[name][0] in col else None

    return _check_samples(JointSamples(data[:, col["t"]], fam("q"), fam("dq"), fam("ddq"), str(p)), joint_names)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def write_trajectory_csv(path, t_s, q_rad, dq_rad_s=None, ddq_rad_s2=None) -> None:
    """Write `t,q1..qn[,dq..][,ddq..]` with round-trip precision (repr of every float)."""
    q = np.atleast_2d(np.asarray(q_rad, float))
    nj = q.shape[1]
    cols = [np.asarray(t_s, float)[:, None], q]
    head = ["t"] + [f"q{i + 1}" for i in range(nj)]
    for name, arr in (("dq", dq_rad_s), ("ddq", ddq_rad_s2)):
        if arr is not None:
            cols.append(np.asarray(arr, float))
            head += [f"{name}{i + 1}" for i in range(nj)]
    table = np.hstack(cols)
    buf = io.StringIO()
    buf.write(",".join(head) + "\n")
    for row in table:
        buf.write(",".join(repr(float(x)) for x in row) + "\n")
    Path(path).write_text(buf.getvalue())


# ----------------------------------------------------------------------------- MCAP
def _decode_joint_state(data):
    r = cdr.CdrReader(data)
    stamp = r.time()
    r.string()
    return stamp, r.strings(), r.f64s(), r.f64s()


def read_trajectory_mcap(path, joint_names, topic: str | None = None) -> JointSamples:
    """JointSamples of one JointState or JointTrajectory topic of an MCAP (module doc)."""
    rec = read_mcap(path, None, what=topic or "")
    by_topic = {ch.topic: ch for ch in rec.channels.values()}
    if topic is None:
        topic = next((t for t in (topics.DESIRED_JOINTS, topics.JOINT_STATES) if t in by_topic), None)
        if topic is None:
            raise UserError(f"{path}: no {topics.DESIRED_JOINTS} or {topics.JOINT_STATES} topic; name one with "
                            f"trajectory.topic (topics: {', '.join(sorted(by_topic)) or 'none'})")
    if topic not in by_topic:
        raise UserError(f"{path}: no topic {topic!r} (topics: {', '.join(sorted(by_topic)) or 'none'})")
    schema = rec.schemas.get(by_topic[topic].schema_id)
    kind = schema.name if schema is not None else "no schema"
    if kind not in (JOINT_STATE, JOINT_TRAJECTORY):
        raise UserError(f"{path}: topic {topic!r} is {kind}, not {JOINT_STATE} or {JOINT_TRAJECTORY}")
    t, q, dq, ddq = [], [], [], []
    where = f"{path} topic {topic}"
    for k, msg in enumerate(rec.of_topic(topic)):
        try:
            if kind == JOINT_STATE:
                stamp, names, pos, vel = _decode_joint_state(msg.data)
                tt, pp, vv, aa = np.array([stamp]), pos[None, :], (vel[None, :] if vel.size else None), None
            else:
                tr = cdr.decode_trajectory(msg.data)
                names, tt, pp = tr.joint_names, tr.t_ns, tr.positions
                vv = tr.velocities if tr.velocities.size else None
                aa = tr.accelerations if tr.accelerations.size else None
        except ValueError as exc:
            raise UserError(f"{where}: message {k + 1} cannot be decoded ({exc})") from None
        idx = []
        for j in joint_names:
            if j not in names:
                raise UserError(f"{where}: message {k + 1} lacks joint {j!r} (it names {', '.join(names)})")
            idx.append(names.index(j))
        if pp.shape[1] != len(names):
            raise UserError(f"{where}: message {k + 1} has {pp.shape[1]} positions for {len(names)} joint names")
        t.append(tt)
        q.append(pp[:, idx])
        dq.append(None if vv is None or vv.shape[1] != len(names) else vv[:, idx])
        ddq.append(None if aa is None or aa.shape[1] != len(names) else aa[:, idx])
    if not t:
        raise UserError(f"{where}: no messages")

    def joined(parts):
        return None if any(p is None for p in parts) else np.vstack(parts)

    t_all = np.concatenate(t).astype(np.int64)
    t_s = (t_all - t_all[0]) / 1e9
    return _check_samples(JointSamples(t_s, np.vstack(q), joined(dq), joined(ddq), where), joint_names)


# ----------------------------------------------------------------------------- the trajectory
@dataclass
class FileTrajectory:
    """q_d(t) interpolating JointSamples; same interface as trajectory.Trajectory (sample, jerk, peaks)."""

    samples: JointSamples
    pieces: list                 # one scipy piecewise polynomial per joint (callable with nu)
    cycles: int
    t_cycle_s: float
    t_task_s: float
    kind: str = "file"

    @property
    def n_joints(self) -> int:
        return self.samples.q_rad.shape[1]

    @property
    def waypoints_rad(self) -> np.ndarray:
        """(K, nj): the pose at the start of each move; row 0 is the start pose (the simulator's
        static start, the modes' default pose)."""
        return rest_phases(self.samples)[3]

    @property
    def cycle_end_s(self) -> list[float]:
        return [(c + 1) * self.t_cycle_s for c in range(self.cycles)]

    # moves and dwells as trajectory.Trajectory has them (criteria.dwell_windows), from rest_phases
    @property
    def segment_start_s(self) -> np.ndarray:
        return rest_phases(self.samples)[0]

    @property
    def segment_times_s(self) -> np.ndarray:
        return rest_phases(self.samples)[1]

    @property
    def dwell_s(self) -> np.ndarray:
        return rest_phases(self.samples)[2]

    def _eval(self, t_s, nu):
        t = np.asarray(t_s, dtype=float)
        tc = np.clip(t, 0.0, self.t_task_s)
        tm = tc - np.floor(tc / self.t_cycle_s) * self.t_cycle_s
        tm = np.where(tc >= self.t_task_s, 0.0 if self.cycles > 1 else self.t_cycle_s, tm)
        out = np.stack([p(tm, nu) for p in self.pieces], axis=-1)
        if nu and self.cycles == 1:
            out = np.where(((t < 0) | (t > self.t_task_s))[..., None], 0.0, out)
        return out

    def sample(self, t_s):
        """Desired joint position, velocity, acceleration at times t_s (any shape S): each S + (nj,)."""
        return self._eval(t_s, 0), self._eval(t_s, 1), self._eval(t_s, 2)

    def jerk(self, t_s):
        return self._eval(t_s, 3)

    def peaks(self, rate_hz: float = 1000.0) -> dict[str, np.ndarray]:
        """Per-joint peaks of |dq|, |ddq|, |dddq| at the samples and at rate_hz in between."""
        t = np.union1d(self.samples.t_s, np.arange(0.0, self.t_cycle_s, 1.0 / rate_hz))
        return {key: np.abs(self._eval(t, nu)).max(axis=0)
                for key, nu in (("velocity", 1), ("acceleration", 2), ("jerk", 3))}


def rest_phases(samples: JointSamples, tol_rad: float = REST_TOL_RAD):
    """(segment_start_s, segment_times_s, dwell_s, waypoints_rad) of the moves between rest phases.

    A rest phase is a run of consecutive samples whose q differ by at most tol_rad (and whose dq,
    when given, is within tol_rad/s of 0): the dwells of a planned load case written by
    `flexrobot trajectory -o`.  A noisy log of a real robot has none: then the whole cycle is one
    move without a dwell.  Layout of trajectory.Trajectory: move k starts at segment_start_s[k]
    from waypoints_rad[k] and is followed by the dwell dwell_s[(k + 1) % K]."""
    q = samples.q_rad
    still = np.abs(np.diff(q, axis=0)).max(axis=1) <= tol_rad          # interval i -> i+1 at rest
    if samples.dq_rad_s is not None:
        slow = np.abs(samples.dq_rad_s).max(axis=1) <= tol_rad
        still &= slow[:-1] & slow[1:]
    t = samples.t_s
    starts, ends, dwells = [], [], []
    i, n = 0, still.size
    while i < n and still[i]:           # a leading rest: the first move starts after it
        i += 1
    while i < n:
        j = i
        while j < n and not still[j]:
            j += 1
        k = j
        while k < n and still[k]:
            k += 1
        starts.append(i)
        ends.append(j)
        dwells.append(t[k] - t[j])
        i = k
    if not starts:                      # at rest throughout: one zero-length move and the whole dwell
        return np.zeros(1), np.zeros(1), np.array([t[-1]]), q[:1].copy()
    start_s = t[starts]
    times_s = t[ends] - start_s
    return start_s, times_s, np.roll(np.array(dwells), 1), q[starts].copy()


def sample_cycle(traj, rate_hz: float):
    """(t, q, dq, ddq) of one cycle of any load case at rate_hz, both ends included (what
    `flexrobot trajectory -o` and a study's stored reference trajectory hold)."""
    n = int(np.ceil(traj.t_cycle_s * rate_hz - 1e-9)) + 1
    t = np.minimum(np.arange(n) / rate_hz, traj.t_cycle_s)
    return (t, *traj.sample(t))


def interpolate(samples: JointSamples) -> list:
    """One piecewise polynomial per joint through the samples (module doc)."""
    t = samples.t_s
    if samples.dq_rad_s is None:
        spline = CubicSpline(t, samples.q_rad, axis=0, bc_type="clamped")
        return [_Component(spline, i) for i in range(samples.q_rad.shape[1])]
    derivs = [samples.q_rad, samples.dq_rad_s] + ([samples.ddq_rad_s2] if samples.ddq_rad_s2 is not None else [])
    return [BPoly.from_derivatives(t, np.stack([d[:, i] for d in derivs], axis=1)) for i in range(samples.q_rad.shape[1])]


@dataclass
class _Component:
    """Joint i of a vector-valued spline, callable like a scalar one."""

    spline: CubicSpline
    i: int

    def __call__(self, t, nu=0):
        return self.spline(t, nu)[..., self.i]


def load_file_trajectory(robot, spec: dict, *, cycles: int | None = None, where: str = "trajectory",
                         rate_hz: float | None = None) -> FileTrajectory:
    """{kind: file, path, topic, cycles} -> FileTrajectory, checked against the robot's joint limits
    at every sample and at the simulation rate (an error names the joint, the time and the value)."""
    for key in spec:
        if key not in SPEC_KEYS:
            raise UserError(f"{where}.{key} is not a key of kind file (allowed: {', '.join(SPEC_KEYS)})")
    path = spec.get("path")
    if not isinstance(path, str) or not path:
        raise UserError(f"{where}.path is missing (a .csv t,q1..qn or an .mcap recording)")
    topic = spec.get("topic")
    if topic is not None and not isinstance(topic, str):
        raise UserError(f"{where}.topic = {topic!r} must be a topic name")
    names = robot.joint_names
    if path.lower().endswith(".csv"):
        if topic is not None:
            raise UserError(f"{where}.topic applies to an MCAP file, not to the CSV {path}")
        samples = read_trajectory_csv(path, names)
    elif path.lower().endswith(".mcap"):
        samples = read_trajectory_mcap(path, names, topic)
    else:
        raise UserError(f"{where}.path = {path!r} must be a .csv (t,q1..qn) or an .mcap recording")
    n = spec.get("cycles", 1) if cycles is None else cycles
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise UserError(f"{where}.cycles = {n!r} must be an integer >= 1")
    if n > 1:
        gap = np.abs(samples.q_rad[-1] - samples.q_rad[0])
        if gap.max() > PERIODIC_TOL_RAD:
            i = int(np.argmax(gap))
            raise UserError(f"{where}.cycles = {n} repeats {path}, but it is not periodic: {names[i]} ends at "
                            f"{samples.q_rad[-1, i]:.6g} rad and starts at {samples.q_rad[0, i]:.6g} rad")
    T = float(samples.t_s[-1])
    traj = FileTrajectory(samples=samples, pieces=interpolate(samples), cycles=int(n), t_cycle_s=T,
                          t_task_s=int(n) * T)
    _check_joint_limits(robot, traj, rate_hz or robot.sim.rate_hz, samples.source)
    return traj


def _check_joint_limits(robot, traj: FileTrajectory, rate_hz: float, source: str) -> None:
    t = np.union1d(traj.samples.t_s, np.arange(0.0, traj.t_cycle_s, 1.0 / rate_hz))
    q, dq, _ = traj.sample(t)
    for i, j in enumerate(robot.joints):
        for values, lo, hi, what, unit in ((q[:, i], j.q_min_rad, j.q_max_rad, "position", "rad"),
                                           (np.abs(dq[:, i]), -np.inf, j.v_max_rad_s, "speed", "rad/s")):
            tol = LIMIT_RTOL * max(1.0, abs(lo) if np.isfinite(lo) else 0.0, abs(hi) if np.isfinite(hi) else 0.0)
            bad = np.flatnonzero((values < lo - tol) | (values > hi + tol))
            if bad.size:
                k = int(np.argmax(np.maximum(lo - values, values - hi)))    # the worst excursion
                lim = f"[{lo:g}, {hi:g}] {unit}" if np.isfinite(lo) else f"v_max = {hi:g} {unit}"
                raise UserError(f"{source}: {j.name} {what} {values[k]:.6g} {unit} at t = {t[k]:.6g} s is beyond "
                                f"joints.{i + 1}.limits {lim}")


__all__ = ["FileTrajectory", "JointSamples", "interpolate", "load_file_trajectory", "read_trajectory_csv",
           "read_trajectory_mcap", "rest_phases", "sample_cycle", "write_trajectory_csv"]
