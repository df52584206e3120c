"""Read the stress series of every critical point from an MCAP written by this project.

The stress stream is topics.STRESS, a trajectory_msgs/msg/JointTrajectory per batch:
joint_names are "<point>.sigma" / "<point>.tau", positions are the stresses in Pa, and a sample's
time is header.stamp + points[i].time_from_start (integer ns, exact). The metadata record
topics.META_POINTS maps point -> material name. Records are read in file order with CRC checks,
so a truncated (or damaged) file yields what is intact before the break; by default that is an
error, with allow_truncated the intact part is returned and marked.
"""

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import topics
from .errors import UserError

STRESS_TYPE = "trajectory_msgs/msg/JointTrajectory"
_MCAP_MAGIC = b"\x89MCAP0\r\n"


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


def _scan(path: Path):
    """Walk the records; returns (channels, schemas, stress messages, metadata, intact)."""
    from mcap.exceptions import InvalidMagic
    from mcap.records import Channel, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, messages, metadata = {}, {}, [], {}
    footer = complete = False
    with open(path, "rb") as f:
        reader = StreamReader(f, validate_crcs=True)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    ch = channels.get(record.channel_id)
                    if ch is not None and ch.topic == topics.STRESS:
                        messages.append(record)
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    footer = True
            complete = footer   # the closing magic was read too
        except InvalidMagic:
            if not footer and not channels and not schemas:
                raise UserError(f"{path} is not an MCAP file (bad magic)") from None
        except Exception:  # any read error past the header: the file breaks off (or is damaged) here
            pass
    return schemas, channels, messages, metadata, complete


def read_stress_series(path, *, allow_truncated: bool = False) -> StressSeries:
    """The stress series of every critical point in the MCAP at path (see the module docstring).

    UserError (one line naming the file and the problem) for: a missing or empty file, a file
    that is not MCAP, a foreign MCAP without the stress topic or with another type, no stress
    messages, inconsistent channels, non-finite stresses, time not increasing, and a truncated
    file unless allow_truncated (then .truncated is set and .messages_read says how much was read).
    """
    p = Path(path)
    if not p.exists():
        raise UserError(f"input file {str(p)!r} not found")
    if p.is_dir():
        raise UserError(f"input {str(p)!r} is a directory, not an MCAP file")
    if p.stat().st_size == 0:
        raise UserError(f"{p} is empty")
    schemas, channels, messages, metadata, complete = _scan(p)
    truncated = not complete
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
    series.point_materials = dict(metadata.get(topics.META_POINTS, {}))
    series.truncated = truncated
    if truncated and not allow_truncated:
        raise UserError(f"{p} is truncated (or damaged): {series.messages_read} stress messages "
                        f"({series.duration_s:.3f} s) are intact; pass --allow-truncated to analyse them")
    return series


def _decode_one(k, message, decode, path):
    """(joint names, sample times ns (n,), positions (n, c)) of one stress message: the project's
    numpy CDR decoder for uniform batches, mcap_ros2's generic decoder for anything else."""
    from mcap.exceptions import McapError

    from . import cdr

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
    from mcap.exceptions import McapError
    from mcap_ros2.decoder import DecoderFactory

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
