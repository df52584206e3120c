"""Read a project run MCAP (flexrobot_common/topics.py contract) into arrays for the review.

Every batched stream is a ``trajectory_msgs/JointTrajectory``: ``joint_names`` name the channels
and sample i of a message sits at t = header.stamp + points[i].time_from_start (ns exact).
The metadata records ``topics.META_RUN`` (robot YAML, t_task_s, mass_kg, J_osc_m) and
``topics.META_POINTS`` (point -> material) travel beside the topics.
"""

from __future__ import annotations

import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap_ros2.decoder import DecoderFactory

from flexrobot_common import cdr, topics
from flexrobot_common.errors import UserError
from flexrobot_common.mcap_reader import read_mcap
from flexrobot_fatigue.material import DEFAULT_MATERIAL
from flexrobot_sim import streams as sim_streams

#: The batched JointTrajectory streams the review shows, in the order it reads them.
RUN_STREAMS = (
    topics.LINK_JOINTS,
    topics.MOTOR_JOINTS,
    topics.DESIRED_JOINTS,
    topics.ELASTIC,
    topics.END_EFFECTOR,
    topics.SECTION_LOADS,
    topics.STRESS,
)
_FIELDS = ("positions", "velocities", "accelerations", "effort")


@dataclass
class Stream:
    """One JointTrajectory stream: n samples of the named channels; absent fields are (n, 0)."""

    names: list[str]
    t_s: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    effort: np.ndarray

    def channel(self, name: str, field_name: str = "positions") -> np.ndarray:
        """The (n,) series of one channel; UserError naming the channel when it is absent."""
        values = getattr(self, field_name)
        if name not in self.names or values.shape[1] != len(self.names):
            raise UserError(f"stream has no {field_name} channel {name!r} (has {self.names})")
        return values[:, self.names.index(name)]


@dataclass
class RunData:
    """What a run MCAP holds: streams by topic, task-cycle ends and the metadata records."""

    path: Path
    streams: dict[str, Stream]
    cycle_end_s: np.ndarray
    meta_run: dict[str, str] = field(default_factory=dict)
    meta_points: dict[str, str] = field(default_factory=dict)
    truncated: bool = False

    @property
    def robot_yaml(self) -> str:
        return self.meta_run.get("robot_yaml", "")

    @property
    def t_task_s(self) -> float:
        """Task duration from META_RUN, else the span of the recorded samples."""
        if "t_task_s" in self.meta_run:
            return float(self.meta_run["t_task_s"])
        spans = [s.t_s[-1] - s.t_s[0] for s in self.streams.values() if s.t_s.size > 1]
        return float(max(spans)) if spans else 0.0

    def stream(self, topic: str) -> Stream | None:
        return self.streams.get(topic)


def _assemble(topic: str, batches: list) -> Stream:
    """Concatenate decoded batches (flexrobot_common.cdr.Trajectory) of one topic in time order."""
    names = list(batches[0].joint_names)
    for b in batches:
        if list(b.joint_names) != names:
            raise UserError(f"{topic}: channel names change mid-stream ({names} -> {list(b.joint_names)})")
    t = np.concatenate([b.t_ns for b in batches])
    n = t.size
    arrays = {}
    for f in _FIELDS:
        blocks = [getattr(b, f) for b in batches]
        # A field present in some batches only cannot be aligned with time: treat it as absent.
        full = bool(names) and all(x.shape[1] == len(names) for x in blocks)
        arrays[f] = np.concatenate(blocks) if full else np.empty((n, 0))
    order = np.argsort(t, kind="stable")
    if np.any(order != np.arange(n)):  # messages may interleave on replay; keep time order
        t = t[order]
        arrays = {f: (a[order] if a.shape[1] else a) for f, a in arrays.items()}
    return Stream(names=names, t_s=t * 1e-9, **arrays)


class _Generic:
    """mcap_ros2's generic decoder for messages the numpy fast path does not take (irregular
    batches, padding from other serialisers), turned into the same cdr.Trajectory."""

    def __init__(self):
        self.factory = DecoderFactory()

    def trajectory(self, topic, data, schema):
        try:
            fn = self.factory.decoder_for("cdr", schema)
            msg = fn(data)
        except (McapError, ValueError, IndexError, struct.error, UnicodeDecodeError, EOFError, TypeError) as exc:
            raise UserError(f"{topic}: undecodable JointTrajectory message ({exc})") from None
        names = list(msg.joint_names)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        off = np.array([p.time_from_start.sec * 1_000_000_000 + p.time_from_start.nanosec for p in msg.points],
                       dtype=np.int64)
        fields = []
        for f in _FIELDS:
            rows = [list(getattr(p, f)) for p in msg.points]
            ok = bool(rows) and all(len(r) == len(names) for r in rows)
            fields.append(np.asarray(rows, dtype=float).reshape(len(rows), -1) if ok else np.empty((len(rows), 0)))
        return cdr.Trajectory(stamp, msg.header.frame_id, names, off, *fields)


def _decode(topic: str, data: bytes, schema, generic: _Generic):
    """A JointTrajectory batch (numpy fast path, generic fallback) or, for the task-cycle topic,
    its stamp in ns."""
    if topic == topics.TASK_CYCLE:
        return cdr.decode_header(data)[0]
    try:
        return cdr.decode_trajectory(data)
    except (ValueError, IndexError, struct.error, UnicodeDecodeError):
        if schema is None:
            raise UserError(f"{topic}: undecodable JointTrajectory message without a schema") from None
        return generic.trajectory(topic, data, schema)


def read_run(path, *, allow_truncated: bool = True) -> RunData:
    """Read the review streams, the task-cycle ends and the metadata of a run MCAP with the
    project's CRC-checked reader (flexrobot_common.mcap_reader): a damaged file is a UserError.

    A file cut short (a recorder killed without closing) is read up to its last complete
    record when ``allow_truncated``, with a warning on stderr saying how much was read and
    where the point materials came from (the run description on topics.RUN_INFO when the
    metadata records, written at the close, are missing); else it is a UserError naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"run file {str(path)!r} does not exist")
    wanted = set(RUN_STREAMS) | {topics.TASK_CYCLE}
    records = read_mcap(path, wanted, allow_truncated=allow_truncated,
                        hint="a truncated file can be reviewed up to its last complete record")
    decoded: dict[str, list] = {t: [] for t in wanted}
    generic = _Generic()
    for m in records.in_log_time_order():
        topic = records.topic(m)
        if topic in wanted:
            decoded[topic].append(_decode(topic, m.data, records.schema(m), generic))
    streams = {t: _assemble(t, m) for t, m in decoded.items() if t in RUN_STREAMS and m}
    if not streams:
        raise UserError(f"{str(path)!r} holds none of the run topics {', '.join(RUN_STREAMS)}")
    meta, source = records.run_records()
    if records.truncated:
        _warn_truncated(path, streams, source)
    cycles = np.sort(np.array(decoded[topics.TASK_CYCLE], dtype=np.int64)) * 1e-9
    return RunData(path=path, streams=streams, cycle_end_s=cycles, meta_run=meta[topics.META_RUN],
                   meta_points=meta[topics.META_POINTS], truncated=records.truncated)


def _warn_truncated(path, streams, source: str) -> None:
    """One stderr line: how much of a truncated file is shown, and where its materials came from."""
    stress = streams.get(topics.STRESS)
    shown = f"{stress.t_s.size} stress samples ({stress.t_s[-1] - stress.t_s[0]:.3f} s)" if stress is not None \
        and stress.t_s.size else f"{max(s.t_s.size for s in streams.values())} samples"
    materials = {"metadata": "point materials from its metadata",
                 "run_info": "point materials from its run description (the metadata records are missing)",
                 "none": f"no point materials recorded: the default material {DEFAULT_MATERIAL} is used"}[source]
    print(f"flexrobot: warning: {path} is truncated; shown up to its last complete record: {shown}; {materials}",
          file=sys.stderr)


def run_from_result(result, name: str = "simulation") -> RunData:
    """The RunData of a SimResult (or one stream() chunk) without going through an MCAP: the same
    topics, channel names and arrays as write_run_mcap writes (flexrobot_sim.streams)."""
    rows = sim_streams.sample_rows(result)
    names = {"joint_names": list(result.joint_names), "elastic_names": list(result.elastic_names),
             "section_load_names": list(result.section_load_names),
             "_stress_channels": topics.stress_channels(result.stress_point_names)}
    t = np.asarray(result.t_s, dtype=float)
    n = t.size
    out = {}
    for topic, (spec, fields) in sim_streams.TRAJECTORY_STREAMS.items():
        chan = list(spec) if isinstance(spec, tuple) else names[spec]
        arrays = {f: np.empty((n, 0)) for f in _FIELDS}
        arrays.update({f: rows[a] for f, a in fields.items()})
        out[topic] = Stream(names=chan, t_s=t, **arrays)
    meta = sim_streams.run_metadata(result)
    return RunData(path=Path(name), streams=out, cycle_end_s=np.asarray(result.cycle_end_s, dtype=float),
                   meta_run=meta[topics.META_RUN], meta_points=meta[topics.META_POINTS])
