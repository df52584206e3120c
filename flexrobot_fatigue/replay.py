"""Read the stress series of every critical point from an MCAP written by this project.

The stress stream is topics.STRESS, a trajectory_msgs/msg/JointTrajectory per batch:
joint_names are "<point>.sigma" / "<point>.tau", positions are the stresses in Pa, and a sample's
time is header.stamp + points[i].time_from_start (integer ns, exact). The metadata record
topics.META_POINTS maps point -> material name (or, in a file cut short before its metadata, the
run description on topics.RUN_INFO). The records come from mcap_reader.read_mcap, the project's
one CRC-checked reader: a damaged file is an error, a truncated one too unless allow_truncated,
then the intact part is returned and marked.
"""

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap_ros2.decoder import DecoderFactory

from flexrobot_common import cdr, topics
from flexrobot_common.errors import UserError
from flexrobot_common.mcap_reader import MAGIC as _MCAP_MAGIC
from flexrobot_common.mcap_reader import read_mcap

STRESS_TYPE = "trajectory_msgs/msg/JointTrajectory"


@dataclass
class StressSeries:
    point_names: list[str]
    t_s: np.ndarray                 # (n,) sample times [s]
    sigma_pa: np.ndarray            # (n, p) normal stress per point [Pa]
    tau_pa: np.ndarray              # (n, p) shear stress per point [Pa]
    point_materials: dict[str, str] = field(default_factory=dict)   # from topics.META_POINTS
    messages_read: int = 0
    truncated: bool = False
    source: str = ""
    cycle_end_s: np.ndarray | None = None   # task-cycle ends [s] (topics.TASK_CYCLE); None: not marked

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if self.t_s.size else 0.0


def is_mcap(path) -> bool:
    """True when the file starts with the MCAP magic."""
    try:
        with open(path, "rb") as f:
            return f.read(len(_MCAP_MAGIC)) == _MCAP_MAGIC
    except OSError:
        return False


def read_stress_series(path, *, allow_truncated: bool = False,
                       truncated_hint: str = "pass --allow-truncated to analyse them") -> StressSeries:
    """The stress series of every critical point in the MCAP at path (see the module docstring).

    UserError (one line naming the file and the problem) for: a missing or empty file, a file
    that is not MCAP, a foreign MCAP without the stress topic or with another type, no stress
    messages, inconsistent channels, non-finite stresses, time not increasing, and a truncated
    file unless allow_truncated (then .truncated is set and .messages_read says how much was read;
    truncated_hint ends the error: what the caller's user can do about it).
    """
    p = Path(path)
    if not p.exists():
        raise UserError(f"input file {str(p)!r} not found")
    if p.is_dir():
        raise UserError(f"input {str(p)!r} is a directory, not an MCAP file")
    records = read_mcap(p, {topics.STRESS, topics.TASK_CYCLE}, allow_truncated=allow_truncated, what=topics.STRESS,
                        hint=truncated_hint)
    schemas, channels, truncated = records.schemas, records.channels, records.truncated
    messages = records.of_topic(topics.STRESS)
    stress_channels = [c for c in channels.values() if c.topic == topics.STRESS]
    if not stress_channels:
        broken = " (and the file is truncated)" if truncated else ""
        found = ", ".join(sorted({c.topic for c in channels.values()})) or "none"
        raise UserError(f"{p} has no {topics.STRESS} topic{broken}: not a flexrobot stress recording "
                        f"(topics: {found})")
    for ch in stress_channels:
        schema = schemas.get(ch.schema_id)
        name = schema.name if schema is not None else "no schema"
        if schema is None or schema.name != STRESS_TYPE or schema.encoding != "ros2msg" \
                or ch.message_encoding != "cdr":
            raise UserError(f"{p}: topic {topics.STRESS} has type {name!r} "
                            f"({ch.message_encoding}), expected {STRESS_TYPE} (cdr)")
    if not messages:
        raise UserError(f"{p}: topic {topics.STRESS} has no messages"
                        + (" (the file is truncated)" if truncated else ""))
    series = _decode(p, messages, schemas, channels)
    run, _source = records.run_records()            # (the run info's copy when a cut file lacks metadata)
    series.point_materials = dict(run[topics.META_POINTS])
    series.truncated = truncated
    series.cycle_end_s = task_cycle_ends(records.of_topic(topics.TASK_CYCLE), p)
    return series


def task_cycle_ends(messages, path) -> np.ndarray | None:
    """Sorted cycle end times [s] of the topics.TASK_CYCLE messages (std_msgs/Header, stamp = the
    end of the cycle); None when the run marks no task cycle."""
    if not messages:
        return None
    ends = []
    for k, message in enumerate(messages):
        try:
            ends.append(cdr.decode_header(message.data)[0])
        except (ValueError, struct.error, UnicodeDecodeError, IndexError):
            raise UserError(f"{path}: task-cycle message {k} cannot be decoded as std_msgs/msg/Header") from None
    return np.unique(np.array(ends, dtype=np.int64)) * 1e-9


def _decode_one(k, message, decode, path):
    """(joint names, sample times ns (n,), positions (n, c)) of one stress message: the project's
    numpy CDR decoder for uniform batches, mcap_ros2's generic decoder for anything else."""
    try:
        tr = cdr.decode_trajectory(message.data)
        if tr.positions.shape[1] == len(tr.joint_names):
            return list(tr.joint_names), tr.t_ns, tr.positions
    except (ValueError, struct.error, UnicodeDecodeError, IndexError):
        pass  # irregular or unusual layout (e.g. trailing padding): the generic decoder handles it
    try:
        msg = decode(message.data)
    except (McapError, struct.error, ValueError, IndexError, UnicodeDecodeError, EOFError) as exc:
        raise UserError(f"{path}: stress message {k} cannot be decoded as {STRESS_TYPE} ({exc})") from None
    names = list(msg.joint_names)
    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    t_ns = np.empty(len(msg.points), dtype=np.int64)
    rows = np.empty((len(msg.points), len(names)))
    for j, point in enumerate(msg.points):
        if len(point.positions) != len(names):
            raise UserError(f"{path}: stress message {k} point {j} has {len(point.positions)} "
                            f"positions for {len(names)} channels")
        t_ns[j] = stamp + point.time_from_start.sec * 1_000_000_000 + point.time_from_start.nanosec
        rows[j] = point.positions
    return names, t_ns, rows


def _decode(path: Path, messages, schemas, channels) -> StressSeries:
    factory = DecoderFactory()
    names = None
    times, blocks = [], []
    for k, message in enumerate(messages):
        ch = channels[message.channel_id]
        try:
            decode = factory.decoder_for(ch.message_encoding, schemas[ch.schema_id])
        except McapError as exc:
            raise UserError(f"{path}: the {STRESS_TYPE} schema cannot be parsed ({exc})") from None
        msg_names, t_ns, rows = _decode_one(k, message, decode, path)
        if names is None:
            names = msg_names
        elif msg_names != names:
            raise UserError(f"{path}: stress message {k} has channels {msg_names}, the first had {names}")
        times.append(t_ns)
        blocks.append(rows)
    try:
        points, sigma_idx, tau_idx = topics.split_stress_channels(names)
    except ValueError as exc:
        raise UserError(f"{path}: {exc}") from None
    t = np.concatenate(times)
    if t.size == 0:
        raise UserError(f"{path}: the stress messages hold no samples")
    values = np.concatenate(blocks, axis=0)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise UserError(f"{path}: stress sample time is not increasing at sample {i} "
                        f"({t[i] * 1e-9:.9f} s after {t[i - 1] * 1e-9:.9f} s)")
    finite = np.isfinite(values)
    if not finite.all():
        i, c = (int(v[0]) for v in np.nonzero(~finite))
        raise UserError(f"{path}: channel {names[c]!r} is {values[i, c]} at {t[i] * 1e-9:.9f} s")
    return StressSeries(point_names=points, t_s=t * 1e-9, sigma_pa=np.ascontiguousarray(values[:, sigma_idx]),
                        tau_pa=np.ascontiguousarray(values[:, tau_idx]), messages_read=len(messages),
                        source=str(path))
