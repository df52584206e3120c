"""SimResult chunks -> the per-topic ROS messages of topics.py, as exact CDR bytes.

The one place that turns simulation output into the topic contract: sim_node publishes these
bytes raw, the recorder stores what it receives (the same bytes) and write_run_mcap (bag.py)
writes them directly, so `flexrobot simulate -o` and sim_node + recorder_node give the same
topics, types and message bytes.

Batching: consecutive samples are grouped into batches of ``batch_size`` samples, across chunk
boundaries (a partial batch waits for the next chunk, or is sent at the end of the run). Per batch,
in this order: one JointTrajectory per stream topic (header.stamp = sim time of the first sample,
points[i].time_from_start = offset of sample i; joint_names name the channels), the latest sample
as sensor_msgs/JointState on JOINT_STATES (link side) and MOTOR_STATES, a std_msgs/Header on
TASK_CYCLE for each task cycle that ended within the batch (stamp = cycle end, frame_id = cycle
index from 0), the display frames (visualization_msgs/MarkerArray on ARM_MARKERS, markers.py) of
the batch's samples when the encoder has a MarkerStream, and /clock = sim time of the batch's last
sample. Times are integer ns,
t_ns = round(t_s * 1e9). Every JointTrajectory carries the run id (run_id_of, also in RUN_INFO
and META_RUN) in header.frame_id, so consumers can tell the runs apart.
"""

import hashlib
import json
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version

import numpy as np

from flexrobot_common import cdr, topics
from flexrobot_common.mcap_writer import SIM_PUBLISHER_QOS
from flexrobot_sim.criteria import CriteriaAccumulator

DEFAULT_BATCH = 100      # samples per message: 10 messages/s/topic at 1 kHz (the per-message cost is the larger one)

RUN_INFO_TYPE = "std_msgs/msg/String"

# Per trajectory topic: (names attribute or fixed names, {JointTrajectoryPoint field: SimResult attribute})
TRAJECTORY_STREAMS = {
    topics.LINK_JOINTS: ("joint_names", {"positions": "q_A_rad", "velocities": "dq_A_rad_s", "effort": "tau_gear_nm"}),
    topics.MOTOR_JOINTS: ("joint_names", {"positions": "q_M_rad", "velocities": "dq_M_rad_s",
                                          "effort": "tau_motor_nm"}),
    topics.DESIRED_JOINTS: ("joint_names", {"positions": "q_d_rad", "velocities": "dq_d_rad_s",
                                            "accelerations": "ddq_d_rad_s2"}),
    topics.ELASTIC: ("elastic_names", {"positions": "q_e", "velocities": "dq_e"}),
    topics.END_EFFECTOR: (topics.EE_CHANNELS, {"positions": "_ee"}),
    topics.SECTION_LOADS: ("section_load_names", {"positions": "section_loads"}),
    topics.STRESS: ("_stress_channels", {"positions": "_stress"}),
}
JOINT_STATE_STREAMS = {
    topics.JOINT_STATES: ("q_A_rad", "dq_A_rad_s", "tau_gear_nm"),
    topics.MOTOR_STATES: ("q_M_rad", "dq_M_rad_s", "tau_motor_nm"),
}
_ROW_ATTRS = sorted({a for _, f in TRAJECTORY_STREAMS.values() for a in f.values()} |
                    {a for f in JOINT_STATE_STREAMS.values() for a in f})


@dataclass(frozen=True)
class StreamMessage:
    topic: str
    data: bytes                                     # exact CDR bytes (encapsulation header first)
    log_time_ns: int                                # sim time the message carries (its stamp)


def published_topics() -> dict[str, str]:
    """Every topic sim_node publishes (topics.SIM_TOPICS plus RUN_INFO) with its type."""
    return {**topics.SIM_TOPICS, topics.RUN_INFO: RUN_INFO_TYPE}


def publisher_qos_dict(topic: str) -> dict:
    """The QoS sim_node offers on a topic, as rosbag2 records it (mcap_writer.qos_dict keys)."""
    if topic == topics.RUN_INFO:
        return {**SIM_PUBLISHER_QOS, "durability": "transient_local"}
    return dict(SIM_PUBLISHER_QOS)


def to_ns(t_s) -> np.ndarray:
    return np.rint(np.asarray(t_s, dtype=np.float64) * 1e9).astype(np.int64)


def _package_version() -> str:
    try:
        return version("flexrobot")
    except PackageNotFoundError:
        return "0+unknown"


_END_ONLY = ("t_task_s", "J_osc_m", "criteria")    # META_RUN values known at the end of a run only


def _run_records(result, t_task_s=None, J_osc_m=None, criteria=None) -> dict[str, dict[str, str]]:
    """META_RUN's "criteria" (JSON of criteria.Criteria.to_dict(), criteria.py) is the given one,
    else the result's own (absent for a result without criteria)."""
    crit = criteria if criteria is not None else getattr(result, "criteria", None)
    records = {
        topics.META_RUN: {
            "robot_yaml": result.robot_yaml,
            "t_task_s": repr(float(result.t_task_s if t_task_s is None else t_task_s)),
            "mass_kg": repr(float(result.mass_kg)),
            "J_osc_m": repr(float(result.J_osc_m if J_osc_m is None else J_osc_m)),
            "version": _package_version(),
        },
        topics.META_POINTS: {p: result.point_materials.get(p, "") for p in result.stress_point_names},
    }
    if crit is not None:
        records[topics.META_RUN]["criteria"] = json.dumps(crit.to_dict(), sort_keys=True)
    return records


def run_id_of(result) -> str:
    """The run id: the first 16 hex digits of the SHA-256 of the run record known at the start
    (stress points, META_RUN without the end-only values, META_POINTS; JSON, sorted keys). A
    function of the run alone, so `flexrobot simulate -o` and sim_node + recorder agree."""
    meta = _run_records(result, t_task_s=0.0, J_osc_m=0.0)
    for key in _END_ONLY:
        meta[topics.META_RUN].pop(key, None)
    record = {"stress_points": list(result.stress_point_names), **meta}
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()[:16]


def run_metadata(result, *, t_task_s=None, J_osc_m=None, run_id: str | None = None,
                 criteria=None) -> dict[str, dict[str, str]]:
    """The MCAP metadata records of a run: topics.META_RUN (with the run id, run_id_of) and
    topics.META_POINTS."""
    meta = _run_records(result, t_task_s, J_osc_m, criteria)
    meta[topics.META_RUN]["run_id"] = run_id_of(result) if run_id is None else run_id
    return meta


def sample_rows(chunk) -> dict[str, np.ndarray]:
    """The per-sample arrays of a chunk (SimResult or stream() chunk) that the streams need, (n, c)
    each, keyed by the names TRAJECTORY_STREAMS maps the message fields to."""
    rows = {a: np.asarray(getattr(chunk, a), dtype=np.float64) for a in _ROW_ATTRS if not a.startswith("_")}
    err = np.asarray(chunk.ee_error_m, dtype=np.float64)
    rows["_ee"] = np.hstack([np.asarray(chunk.ee_desired_m, dtype=np.float64),
                             np.asarray(chunk.ee_actual_m, dtype=np.float64), err,
                             np.linalg.norm(err, axis=1, keepdims=True)])
    sigma = np.asarray(chunk.sigma_pa, dtype=np.float64)
    tau = np.asarray(chunk.tau_pa, dtype=np.float64)
    rows["_stress"] = np.stack([sigma, tau], axis=2).reshape(sigma.shape[0], -1)   # <p>.sigma, <p>.tau
    n = np.asarray(chunk.t_s).shape[0]
    for a, v in rows.items():
        rows[a] = v.reshape(n, -1)
    return rows


class SimStreamEncoder:
    """Stateful: turns consecutive SimResult chunks of one run into the batched messages."""

    def __init__(self, joint_names, elastic_names, section_load_names, stress_point_names, *,
                 batch_size: int = DEFAULT_BATCH, markers=None):
        if int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.batch_size = int(batch_size)
        self.names = {
            "joint_names": list(joint_names),
            "elastic_names": list(elastic_names),
            "section_load_names": list(section_load_names),
            "_stress_channels": topics.stress_channels(stress_point_names),
        }
        self.stress_point_names = list(stress_point_names)
        self._pending_t: np.ndarray = np.empty(0, np.int64)
        self._pending: dict[str, np.ndarray] | None = None
        self._cycle_ends: list[int] = []           # ns, not yet announced
        self._cycles_announced = 0
        self._last_cycle_ns: int | None = None
        self._dt_ns = 0
        self.samples_out = 0
        self.J_osc_m = 0.0
        self.t_first_s: float | None = None
        self.t_last_s: float | None = None
        self.run_id: str | None = None             # run_id_of the first chunk (or run_info's result)
        self.criteria: CriteriaAccumulator | None = None    # the run criteria over the chunks encoded
        # display frames (markers.MarkerStream, or None): made per chunk, sent with the batch of their sample
        self.markers = markers
        self._marker_frames: list[tuple[int, bytes]] = []

    @classmethod
    def from_result(cls, result, *, batch_size: int = DEFAULT_BATCH, markers=None) -> "SimStreamEncoder":
        return cls(result.joint_names, result.elastic_names, result.section_load_names,
                   result.stress_point_names, batch_size=batch_size, markers=markers)

    def _names(self, spec):
        return list(spec) if isinstance(spec, tuple) else self.names[spec]

    # -- per batch ----------------------------------------------------------------------------
    def _batch(self, t_ns: np.ndarray, rows: dict[str, np.ndarray], out: list) -> None:
        stamp = int(t_ns[0])
        offsets = t_ns - stamp
        for topic, (names, fields) in TRAJECTORY_STREAMS.items():
            data = cdr.encode_trajectory(stamp, self._names(names), offsets, frame_id=self.run_id or "",
                                         **{f: rows[a] for f, a in fields.items()})
            out.append(StreamMessage(topic, data, stamp))
        last = int(t_ns[-1])
        for topic, (q, dq, eff) in JOINT_STATE_STREAMS.items():
            data = cdr.encode_joint_state(last, self.names["joint_names"], rows[q][-1], rows[dq][-1], rows[eff][-1])
            out.append(StreamMessage(topic, data, last))
        half = self._dt_ns // 2
        while self._cycle_ends and self._cycle_ends[0] <= last + half:
            end = self._cycle_ends.pop(0)
            out.append(StreamMessage(topics.TASK_CYCLE, cdr.encode_header(end, str(self._cycles_announced)), end))
            self._cycles_announced += 1
        while self._marker_frames and self._marker_frames[0][0] <= last:
            t_frame, data = self._marker_frames.pop(0)
            out.append(StreamMessage(topics.ARM_MARKERS, data, t_frame))
        out.append(StreamMessage(topics.CLOCK, cdr.encode_clock(last), last))
        self.samples_out += t_ns.size

    def encode(self, chunk, *, final: bool = False) -> list[StreamMessage]:
        """Messages for a chunk (a SimResult slice continuing the previous one, or None), in
        publishing order; final=True also sends the partial batch and any remaining cycle ends."""
        out: list[StreamMessage] = []
        t_ns = to_ns(chunk.t_s) if chunk is not None else np.empty(0, np.int64)
        if t_ns.size:
            if self.run_id is None:
                self.run_id = run_id_of(chunk)
            rows = sample_rows(chunk)
            if self.markers is not None:      # (the whole chunk at once: the frames are vectorised)
                self._marker_frames += self.markers.frames(t_ns, rows["q_A_rad"], rows["q_e"],
                                                           rows["_ee"][:, 0:3], rows["_ee"][:, 3:6])
            if t_ns.size > 1:
                self._dt_ns = int(t_ns[1] - t_ns[0])
            self.J_osc_m = max(self.J_osc_m, float(chunk.J_osc_m))
            if getattr(chunk, "criteria", None) is not None:
                if self.criteria is None:
                    self.criteria = CriteriaAccumulator(chunk.dwell_windows_s or [], chunk.criteria.settle_tol_m,
                                                        chunk.dwell_rest_error_m)
                self.criteria.update(chunk.t_s, chunk.ee_error_m, chunk.ee_rot_error_rad, chunk.ee_elastic_m)
            self.t_first_s = float(chunk.t_s[0]) if self.t_first_s is None else self.t_first_s
            self.t_last_s = float(chunk.t_s[-1])
            for end in to_ns(getattr(chunk, "cycle_end_s", ())):
                if self._last_cycle_ns is None or end > self._last_cycle_ns:
                    self._cycle_ends.append(int(end))
                    self._last_cycle_ns = int(end)
            if self._pending is not None and self._pending_t.size:
                t_ns = np.concatenate([self._pending_t, t_ns])
                rows = {a: np.concatenate([self._pending[a], v]) for a, v in rows.items()}
            b = self.batch_size
            full = (t_ns.size // b) * b
            for i in range(0, full, b):
                self._batch(t_ns[i:i + b], {a: v[i:i + b] for a, v in rows.items()}, out)
            self._pending_t = t_ns[full:]
            self._pending = {a: v[full:] for a, v in rows.items()}
        if final:
            if self._pending is not None and self._pending_t.size:
                self._batch(self._pending_t, self._pending, out)
                self._pending_t = np.empty(0, np.int64)
            last = int(to_ns(self.t_last_s)) if self.t_last_s is not None else 0
            for end in self._cycle_ends:
                out.append(StreamMessage(topics.TASK_CYCLE, cdr.encode_header(end, str(self._cycles_announced)),
                                         max(end, last)))
                self._cycles_announced += 1
            self._cycle_ends = []
        return out

    # -- run description ----------------------------------------------------------------------
    def run_info(self, result, *, final: bool, t_task_s=None, J_osc_m=None, criteria=None) -> dict:
        """RUN_INFO content: the META_RUN and META_POINTS records of `result` (t_task_s, J_osc_m
        and criteria may be given; J_osc_m and criteria default to the run over the chunks encoded);
        the start version lacks t_task_s, J_osc_m and criteria (known at the end only)."""
        if self.run_id is None:
            self.run_id = run_id_of(result)
        if criteria is None and self.criteria is not None:
            criteria = self.criteria.result()
        meta = run_metadata(result, t_task_s=0.0 if t_task_s is None and not final else t_task_s,
                            J_osc_m=self.J_osc_m if J_osc_m is None else J_osc_m, run_id=self.run_id,
                            criteria=criteria)
        if not final:
            for key in _END_ONLY:
                meta[topics.META_RUN].pop(key, None)
        return {"final": final, "run_id": self.run_id, "stress_points": self.stress_point_names, **meta}

    @property
    def t_task_s(self) -> float:
        return 0.0 if self.t_first_s is None else self.t_last_s - self.t_first_s

    def run_info_messages(self, result, *, final: bool, **values) -> list[StreamMessage]:
        """The RUN_INFO message (std_msgs/String, JSON of run_info()) at the start or the end."""
        stamp = 0 if not final or self.t_last_s is None else int(to_ns(self.t_last_s))
        text = json.dumps(self.run_info(result, final=final, **values), sort_keys=True)
        return [StreamMessage(topics.RUN_INFO, cdr.encode_string(text), stamp)]

