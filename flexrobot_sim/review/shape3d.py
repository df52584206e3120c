"""The robot in 3D over sim time: deformed links (exaggerated), joints, end-effector paths.

Entities (z up, m):
- ``robot/ee/desired_path``, ``robot/ee/actual_path``  static strips of the whole task
- ``robot/ee/desired``, ``robot/ee/actual``            the end effector at each frame
- ``robot/links``        deformed link centre lines, elastic coordinates x factor (per frame)
- ``robot/rigid``        the same links with q_e = 0 (thin grey), for comparison
- ``robot/skeleton``     rigid connectors: base -> housing -> link root, link tip -> next housing, last tip -> EE
- ``robot/housings``     joint housing centres of mass
- ``robot/ee/displayed`` end effector of the displayed (exaggerated) robot
The robot comes from the run's own description (META_RUN robot_yaml) through the simulator's
model (flexrobot_sim.dynamics.model.build_model, flexrobot_sim.dynamics.kinematics.centre_line).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rerun as rr

from flexrobot_common import topics
from flexrobot_common.yaml_file import parse_yaml
from flexrobot_sim.dynamics.kinematics import centre_line
from flexrobot_sim.dynamics.model import build_model
from flexrobot_sim.robot import parse_robot

from .blueprint import TIMELINE
from .reader import RunData

DESIRED_COLOR = (80, 200, 120)
ACTUAL_COLOR = (240, 120, 40)
LINK_COLOR = (170, 190, 230)
JOINT_COLOR = (240, 240, 240)
RIGID_COLOR = (110, 110, 110)
PATH_RADIUS = rr.Radius.ui_points(1.5)     # screen-size lines: the paths are mm apart
EE_RADIUS = rr.Radius.ui_points(5.0)


def frame_indices(t_s: np.ndarray, frame_rate_hz: float) -> np.ndarray:
    """Indices of the samples shown as 3D frames: about frame_rate_hz, first and last included."""
    if t_s.size == 0:
        return np.empty(0, dtype=np.int64)
    if frame_rate_hz <= 0 or t_s.size < 2:
        return np.arange(t_s.size)
    dt = float(np.median(np.diff(t_s)))
    step = max(1, int(round(1.0 / (frame_rate_hz * dt)))) if dt > 0 else 1
    idx = np.arange(0, t_s.size, step)
    return idx if idx[-1] == t_s.size - 1 else np.append(idx, t_s.size - 1)


def nice_factor(x: float) -> float:
    """The largest of 1, 2, 5 x 10^k not above x (at least 1): a readable exaggeration factor."""
    if not np.isfinite(x) or x <= 1.0:
        return 1.0
    e = np.floor(np.log10(x))
    for m in (5.0, 2.0, 1.0):
        if m * 10**e <= x:
            return float(m * 10**e)
    return float(10**e)


def ee_positions(run: RunData):
    """(t_s, desired (n, 3), actual (n, 3)) from the end-effector stream, or None."""
    s = run.stream(topics.END_EFFECTOR)
    if s is None or not all(c in s.names for c in topics.EE_CHANNELS[:6]):
        return None
    des = np.column_stack([s.channel(f"desired.{a}") for a in "xyz"])
    act = np.column_stack([s.channel(f"actual.{a}") for a in "xyz"])
    return s.t_s, des, act


def log_robot(rec: rr.RecordingStream, run: RunData, summary, *, exaggeration: float | None = None,
              frame_rate_hz: float = 50.0) -> None:
    """Log the 3D scene of a run; records the frame count and the factor used in `summary`."""
    rec.log("robot", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    log_ee(rec, run, summary, frame_rate_hz=frame_rate_hz, paths="static")
    frames = deformed_frames(run, exaggeration=exaggeration, frame_rate_hz=frame_rate_hz)
    if isinstance(frames, str):
        summary.notes.append(f"3D view shows the end-effector paths only: {frames}")
        return
    summary.exaggeration = frames.factor
    log_frames(rec, frames, summary)


def log_ee(rec: rr.RecordingStream, run: RunData, summary, *, frame_rate_hz: float, paths: str = "static",
           trail=None) -> None:
    """End effector at the frames and its paths: paths="static" logs the whole task's paths;
    paths="trail" logs `trail` = (t_end, desired (m, 3), actual (m, 3)) at t_end (live view)."""
    ee = ee_positions(run)
    if ee is not None:
        t, des, act = ee
        if paths == "static":
            rec.log("robot/ee/desired_path", rr.LineStrips3D([des], colors=DESIRED_COLOR, radii=PATH_RADIUS),
                    static=True)
            rec.log("robot/ee/actual_path", rr.LineStrips3D([act], colors=ACTUAL_COLOR, radii=PATH_RADIUS),
                    static=True)
        elif trail is not None:
            t_end, tdes, tact = trail
            rec.set_time(TIMELINE, duration=float(t_end))
            rec.log("robot/ee/desired_path", rr.LineStrips3D([tdes], colors=DESIRED_COLOR, radii=PATH_RADIUS))
            rec.log("robot/ee/actual_path", rr.LineStrips3D([tact], colors=ACTUAL_COLOR, radii=PATH_RADIUS))
        idx = frame_indices(t, frame_rate_hz)
        times = [rr.TimeColumn(TIMELINE, duration=t[idx])]
        rec.send_columns("robot/ee/desired", indexes=times,
                         columns=rr.Points3D.columns(positions=des[idx]).partition(np.ones(idx.size, int)))
        rec.send_columns("robot/ee/actual", indexes=times,
                         columns=rr.Points3D.columns(positions=act[idx]).partition(np.ones(idx.size, int)))
        rec.log("robot/ee/desired", rr.Points3D.from_fields(colors=DESIRED_COLOR, radii=EE_RADIUS,
                                                            labels=["desired"]), static=True)
        rec.log("robot/ee/actual", rr.Points3D.from_fields(colors=ACTUAL_COLOR, radii=EE_RADIUS,
                                                           labels=["actual"]), static=True)
        summary.entities["robot/ee/desired"] = summary.entities["robot/ee/actual"] = int(idx.size)
        summary.n_frames = int(idx.size)


def log_frames(rec: rr.RecordingStream, fr: RobotFrames, summary) -> None:
    """The robot at each frame: deformed links (exaggerated), rigid ghost, housings, skeleton, EE."""
    n, nl, npts, _ = fr.links.shape
    times = [rr.TimeColumn(TIMELINE, duration=fr.t_s)]

    def strips(path, arr, per_frame):
        rec.send_columns(path, indexes=times, columns=rr.LineStrips3D.columns(
            strips=list(arr.reshape(n * per_frame, -1, 3))).partition(np.full(n, per_frame)))
        summary.entities[path] = int(n)

    strips("robot/links", fr.links, nl)
    strips("robot/rigid", fr.rigid, nl)
    strips("robot/skeleton", fr.skeleton, fr.skeleton.shape[1])
    rec.send_columns("robot/housings", indexes=times, columns=rr.Points3D.columns(
        positions=fr.housings.reshape(-1, 3)).partition(np.full(n, fr.housings.shape[1])))
    rec.send_columns("robot/ee/displayed", indexes=times, columns=rr.Points3D.columns(
        positions=fr.ee).partition(np.ones(n, int)))
    summary.entities["robot/housings"] = summary.entities["robot/ee/displayed"] = int(n)
    rec.log("robot/links", rr.LineStrips3D.from_fields(colors=LINK_COLOR, radii=0.012), static=True)
    rec.log("robot/rigid", rr.LineStrips3D.from_fields(colors=RIGID_COLOR, radii=rr.Radius.ui_points(1.0)),
            static=True)
    rec.log("robot/skeleton", rr.LineStrips3D.from_fields(colors=RIGID_COLOR, radii=0.008), static=True)
    rec.log("robot/housings", rr.Points3D.from_fields(colors=JOINT_COLOR, radii=0.03), static=True)
    rec.log("robot/ee/displayed", rr.Points3D.from_fields(colors=LINK_COLOR, radii=EE_RADIUS,
                                                          labels=[f"tip, deformation x{fr.factor:g}"]),
            static=True)
    summary.n_frames = int(n)


@dataclass
class RobotFrames:
    """The robot at the 3D frames: link centre lines, housings, end effector (exaggerated q_e)."""

    t_s: np.ndarray          # (n,)
    links: np.ndarray        # (n, n_links, n_points, 3) root, Gauss slices, tip of each link
    rigid: np.ndarray        # (n, n_links, n_points, 3) the same with q_e = 0
    housings: np.ndarray     # (n, nj, 3) housing centres of mass
    ee: np.ndarray           # (n, 3) end effector of the displayed (exaggerated) robot
    skeleton: np.ndarray     # (n, n_segments, 2, 3) rigid connectors between housings, links and EE
    factor: float
    max_deflection_m: float  # largest true lateral tip deflection of any link at the frames


def robot_model(run: RunData):
    """(Robot, Model) from the run's robot description (META_RUN robot_yaml), or a reason string."""
    text = run.robot_yaml
    if not text.strip():
        return "the run carries no robot description (metadata robot_yaml)"
    try:
        robot = parse_robot(parse_yaml(text))
        return robot, build_model(robot)
    except Exception as exc:  # noqa: BLE001 - any failure only costs the 3D robot, never the review
        return f"the run's robot description cannot be rebuilt ({type(exc).__name__}: {exc})"


def _columns(stream, names, t):
    """stream channels `names` at times t (the stream's own samples when they coincide)."""
    idx = [stream.names.index(n) for n in names]
    vals = stream.positions[:, idx]
    if stream.t_s.shape == t.shape and np.array_equal(stream.t_s, t):
        return vals
    return np.column_stack([np.interp(t, stream.t_s, vals[:, k]) for k in range(len(idx))])


def _pose(q_A, q_e, D):
    """Link point lists, housings, EE and rigid connectors at (q_A, q_e) (kinematics.centre_line)."""
    cl = centre_line(np.concatenate([q_A, q_A, q_e]), D)
    return cl.links, cl.housings, cl.ee_m, cl.segments


def deformed_frames(run: RunData, *, exaggeration: float | None, frame_rate_hz: float, model=None):
    """RobotFrames of the run (q_A from the link stream, q_e from the elastic stream), or a reason string.

    model: the flexrobot_sim.dynamics.model.Model to use (default: rebuilt from the run's robot description)."""
    if model is None:
        got = robot_model(run)
        if isinstance(got, str):
            return got
        model = got[1]
    D = model.data
    link, elastic = run.stream(topics.LINK_JOINTS), run.stream(topics.ELASTIC)
    if link is None or link.positions.shape[1] == 0:
        return "the run has no link angles (topic /flexrobot/link_joints)"
    missing = [n for n in model.joint_names if n not in link.names]
    if missing:
        return f"the link stream lacks the robot's joints {missing}"
    idx = frame_indices(link.t_s, frame_rate_hz)
    t = link.t_s[idx]
    qa = _columns(link, model.joint_names, link.t_s)[idx]
    if model.ne:
        if elastic is None or any(n not in elastic.names for n in model.elastic_names):
            return "the run's elastic coordinates do not match its robot description"
        qe = _columns(elastic, model.elastic_names, t)
    else:
        qe = np.zeros((t.size, 0))
    defl = 0.0
    for lk in range(D.l_L.size):
        e0, ne = int(D.l_e0[lk]), int(D.l_ne[lk])
        lateral = np.einsum("ij,nj->ni", D.t_G[lk, :, :ne], qe[:, e0:e0 + ne])
        defl = max(defl, float(np.max(np.linalg.norm(lateral, axis=1), initial=0.0)))
    if exaggeration is None:
        # about 8 % of the longest link at the largest deflection: visible, still readable
        exaggeration = nice_factor(0.08 * (float(D.l_L.max()) if D.l_L.size else 1.0) / defl) if defl > 0 else 1.0
    n, nl = t.size, int(D.l_L.size)
    npts = int(max(D.l_np, default=0)) + 2
    links = np.empty((n, nl, npts, 3))
    rigid = np.empty_like(links)
    hous = np.empty((n, D.nj, 3))
    ee = np.empty((n, 3))
    zero = np.zeros(qe.shape[1])
    for i in range(n):  # the chain is per-state numba code; frames are few (frame_rate_hz)
        pts, hous[i], ee[i], sg = _pose(qa[i], exaggeration * qe[i], D)
        rpts = _pose(qa[i], zero, D)[0]
        if i == 0:
            skel = np.empty((n, *sg.shape))
        skel[i] = sg
        for lk in range(nl):
            links[i, lk] = _pad(pts[lk], npts)
            rigid[i, lk] = _pad(rpts[lk], npts)
    return RobotFrames(t, links, rigid, hous, ee, skel, float(exaggeration), defl)


def _pad(p: np.ndarray, n: int) -> np.ndarray:
    """Repeat the last point so links with fewer stations fit one array."""
    return p if p.shape[0] == n else np.vstack([p, np.repeat(p[-1:], n - p.shape[0], axis=0)])
