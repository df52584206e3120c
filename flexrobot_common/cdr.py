"""CDR (OMG DDS-XTypes XCDR1, little endian) bytes of the few standard ROS 2 messages flexrobot
streams, built without rclpy so that `flexrobot simulate -o`, the sim node and the replay agree
byte for byte with what a raw DDS subscription receives from a typed rclpy publisher.

The batched ``trajectory_msgs/JointTrajectory`` (topics.py) is encoded and decoded with numpy in
O(1) Python steps per message: every point of a flexrobot batch has the same field lengths, so
point layouts repeat with period 1 or 2 (the 8-byte alignment of the doubles alternates), and
the channel names and point layout of a stream repeat from message to message, so the decoder
recognises recently seen ones by their bytes instead of parsing them again.
Alignment is relative to the first byte after the 4-byte encapsulation header; padding is zero
and the message is padded to a multiple of 4 bytes, as FastDDS sends it to another process (and
as a raw subscription there receives it; rclpy.serialization.serialize_message instead leaves
garbage in the padding and may append 4 more bytes, which strict readers such as rosbags reject).
"""

import contextlib
import functools
import struct
from dataclasses import dataclass

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"          # CDR_LE, options 0
TRAJECTORY_FIELDS = ("positions", "velocities", "accelerations", "effort")
_NS = 1_000_000_000


def split_ns(t_ns: int) -> tuple[int, int]:
    """builtin_interfaces Time/Duration (sec, nanosec) of a time in ns (nanosec in [0, 1e9))."""
    sec, nsec = divmod(int(t_ns), _NS)
    return sec, nsec


class CdrWriter:
    """Append-only CDR writer for the small messages (headers, names, short sequences)."""

    def __init__(self):
        self.buf = bytearray(ENCAPSULATION)

    @property
    def pos(self) -> int:
        return len(self.buf) - 4

    def align(self, n: int) -> None:
        self.buf += b"\x00" * (-self.pos % n)

    def u8(self, v: int) -> None:
        self.buf += struct.pack("<B", v)

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += struct.pack("<I", v)

    def time(self, t_ns: int) -> None:
        """builtin_interfaces/Time or Duration."""
        sec, nsec = split_ns(t_ns)
        self.align(4)
        self.buf += struct.pack("<iI", sec, nsec)

    def string(self, s: str) -> None:
        raw = s.encode()
        self.u32(len(raw) + 1)
        self.buf += raw + b"\x00"

    def strings(self, items) -> None:
        self.u32(len(items))
        for s in items:
            self.string(s)

    def f64s(self, values) -> None:
        a = np.ascontiguousarray(values, dtype="<f8").ravel()
        self.u32(a.size)
        if a.size:
            self.align(8)
            self.buf += a.tobytes()

    def header(self, stamp_ns: int, frame_id: str = "") -> None:
        """std_msgs/Header."""
        self.time(stamp_ns)
        self.string(frame_id)

    def bytes(self) -> bytes:
        """The message, zero-padded to a multiple of 4 bytes as FastDDS puts it on the wire."""
        self.align(4)
        return bytes(self.buf)


class CdrReader:
    """Sequential CDR reader with bounds checks (ValueError on truncated or absurd data)."""

    def __init__(self, data):
        self.data = memoryview(data)
        if len(self.data) < 4 or bytes(self.data[:2]) != b"\x00\x01":
            raise ValueError("not little-endian CDR (bad encapsulation header)")
        self.pos = 0                                  # relative to the alignment origin

    def _take(self, n: int) -> memoryview:
        start = 4 + self.pos
        if n < 0 or start + n > len(self.data):
            raise ValueError(f"CDR data truncated at byte {start} (need {n} more)")
        self.pos += n
        return self.data[start:start + n]

    def align(self, n: int) -> None:
        self._take(-self.pos % n)

    def u8(self) -> int:
        return self._take(1)[0]

    def u32(self) -> int:
        self.align(4)
        return struct.unpack("<I", self._take(4))[0]

    def time(self) -> int:
        self.align(4)
        sec, nsec = struct.unpack("<iI", self._take(8))
        return sec * _NS + nsec

    def string(self) -> str:
        n = self.u32()
        raw = bytes(self._take(n))
        if n == 0 or raw[-1] != 0:
            raise ValueError("CDR string without terminating NUL")
        return raw[:-1].decode()

    def strings(self) -> list[str]:
        n = self.u32()
        if n > len(self.data):
            raise ValueError(f"absurd sequence length {n}")
        return [self.string() for _ in range(n)]

    def f64s(self) -> np.ndarray:
        n = self.u32()
        if n == 0:
            return np.empty(0)
        self.align(8)
        return np.frombuffer(self._take(8 * n), dtype="<f8").copy()

    @property
    def remaining(self) -> int:
        return len(self.data) - 4 - self.pos


# --- the batched JointTrajectory --------------------------------------------------------------

@dataclass
class Trajectory:
    """A decoded flexrobot JointTrajectory batch: n samples x c channels."""

    stamp_ns: int
    frame_id: str
    joint_names: list[str]
    offsets_ns: np.ndarray                      # (n,) int64, time_from_start of each point
    positions: np.ndarray                       # (n, c) or (n, 0) when the field is empty
    velocities: np.ndarray
    accelerations: np.ndarray
    effort: np.ndarray

    @property
    def t_ns(self) -> np.ndarray:
        """Sample times, ns: header.stamp + time_from_start (exact)."""
        return self.stamp_ns + self.offsets_ns

    @property
    def t_s(self) -> np.ndarray:
        return self.t_ns / 1e9


def _point_layout(start_mod8: int, counts) -> tuple[int, list[int], list[int], int]:
    """(size, count offsets, data offsets, duration offset) of one point starting at an offset
    that is 4-aligned and == start_mod8 (mod 8); offsets relative to the point start."""
    pos = start_mod8
    count_off, data_off = [], []
    for c in counts:
        pos += -pos % 4
        count_off.append(pos - start_mod8)
        pos += 4
        if c:
            pos += -pos % 8
        data_off.append(pos - start_mod8)
        pos += 8 * c
    pos += -pos % 4
    dur_off = pos - start_mod8
    pos += 8
    return pos - start_mod8, count_off, data_off, dur_off


class _Plan:
    """Byte layout of the points of a uniform JointTrajectory (every point has the same field
    lengths), cached per (first point offset, n, counts): gather/scatter indices of the data
    (in doubles), the durations and the sequence counts (in 4-byte words) from the alignment
    origin, and the counts every such message carries. Every double is 8-aligned and every
    count and duration 4-aligned from the origin, so typed views index them directly."""

    def __init__(self, first: int, n: int, counts: tuple[int, ...]):
        # A point's layout depends only on its start (mod 8): 0 or 4. From the second point on
        # the parities are periodic with period <= 2, so no Python loop over points is needed.
        lay = {p: _point_layout(p, counts) for p in (0, 4)}
        p0 = first % 8
        q1 = (p0 + lay[p0][0]) % 8
        q2 = (q1 + lay[q1][0]) % 8
        par = np.where(np.arange(n) % 2 == 1, q1, q2)
        par[0] = p0
        sel = (par == 4).astype(np.intp)
        size = np.array([lay[0][0], lay[4][0]], dtype=np.int64)[sel]
        starts = first + np.concatenate(([0], np.cumsum(size[:-1])))
        self.end = int(starts[-1] + size[-1])                         # bytes after the origin

        def absolute(pick):
            return starts + np.array([pick(lay[0]), pick(lay[4])], dtype=np.int64)[sel]

        self.data_idx = [absolute(lambda L, k=k: L[2][k])[:, None] // 8 + np.arange(c)
                         for k, c in enumerate(counts)]               # (n, c) doubles
        dur = absolute(lambda L: L[3]) // 4
        self.sec_idx, self.nsec_idx = dur, dur + 1                    # (n,) words
        self.count_idx = np.stack([absolute(lambda L, k=k: L[1][k]) // 4 for k in range(len(counts))], axis=1)
        self.count_words = np.broadcast_to(np.array(counts, dtype="<u4"), self.count_idx.shape)
        # what encode_trajectory starts from: zeros and the counts, the body at byte 8 (8-aligned)
        self.blank = np.zeros(8 + self.end, dtype=np.uint8)
        self.blank[8:].view("<u4")[self.count_idx] = self.count_words


@functools.lru_cache(maxsize=256)
def _head_block(frame_id: str, names: tuple[str, ...]) -> bytes:
    """The CDR of header.frame_id and joint_names, from byte 8 (after the stamp) to the 4-aligned
    point count; position independent from any 8-aligned start."""
    w = CdrWriter()
    w.time(0)
    w.string(frame_id)
    w.strings(list(names))
    w.align(4)
    return bytes(w.buf[12:])


@functools.lru_cache(maxsize=256)
def _plan(first: int, n: int, counts: tuple[int, ...]) -> _Plan:
    return _Plan(first, n, counts)


@functools.lru_cache(maxsize=256)
def _point_sizes(counts: tuple[int, ...]) -> tuple[int, int]:
    """Bytes of a point starting at 0 and at 4 (mod 8)."""
    return _point_layout(0, counts)[0], _point_layout(4, counts)[0]


def _checked_plan(first: int, n: int, counts: tuple[int, ...], words: np.ndarray, n_bytes: int) -> _Plan:
    """The plan of n points with these field lengths; ValueError unless the n_bytes after the
    origin (words: them as 4-byte words) are exactly such points."""
    size = _point_sizes(counts)
    p0 = first % 8                     # the start parities of _Plan: p0, then q1 (odd), q2 (even)
    q1 = (p0 + size[p0 // 4]) % 8
    q2 = (q1 + size[q1 // 4]) % 8
    end = first + size[p0 // 4] + n // 2 * size[q1 // 4] + (n - 1) // 2 * size[q2 // 4]
    if n_bytes != end:                 # (before the plan: a corrupt n would make it huge)
        raise ValueError(f"points have irregular lengths ({n_bytes} bytes, {end} expected for "
                         f"{n} points of {list(counts)} values)")
    plan = _plan(first, n, counts)
    bad = words.take(plan.count_idx) != plan.count_words     # (take: several times faster than [])
    if bad.any():
        raise ValueError(f"point {int(np.flatnonzero(bad.any(axis=1))[0])} has other field lengths than "
                         f"point 0 ({list(counts)})")
    return plan


def encode_trajectory(stamp_ns: int, joint_names, offsets_ns, *, positions=None, velocities=None,
                      accelerations=None, effort=None, frame_id: str = "") -> bytes:
    """CDR of a trajectory_msgs/JointTrajectory with n points; each given field is (n, c) with
    c = len(joint_names) (or any fixed width), absent fields are empty sequences."""
    offsets_ns = np.asarray(offsets_ns, dtype=np.int64).ravel()
    n = offsets_ns.size
    fields = []
    for arr in (positions, velocities, accelerations, effort):
        a = None if arr is None or n == 0 else np.ascontiguousarray(arr, dtype="<f8").reshape(n, -1)
        fields.append(a if a is not None and a.shape[1] else None)
    counts = tuple(0 if a is None else a.shape[1] for a in fields)

    head = b"".join((ENCAPSULATION, struct.pack("<iI", *split_ns(stamp_ns)),
                     _head_block(frame_id, tuple(joint_names)), struct.pack("<I", n)))
    if n == 0:
        return head
    first = len(head) - 4
    plan = _plan(first, n, counts)
    raw = plan.blank.copy()
    raw[4:4 + len(head)] = np.frombuffer(head, dtype=np.uint8)
    words = raw[8:].view("<u4")
    doubles = raw[8:8 + plan.end // 8 * 8].view("<f8")
    for k, a in enumerate(fields):
        if a is not None:
            doubles[plan.data_idx[k]] = a
    sec, nsec = np.divmod(offsets_ns, _NS)
    words[plan.sec_idx] = sec.astype("<i4").view("<u4")
    words[plan.nsec_idx] = nsec
    return raw[4:8 + plan.end].tobytes()


# Names blocks of the trajectories decoded lately, newest first: a stream repeats its channel
# names in every message, so matching the bytes replaces parsing the strings.
_NAMES_SEEN = 16
_names_seen: list[tuple[bytes, tuple[str, ...]]] = []


def _joint_names(r: CdrReader, raw: bytes) -> list[str]:
    """r.strings() of the names block at the reader's position. A block seen before parses to the
    same names wherever it starts 4-aligned (the parse reads exactly its bytes), so matching its
    bytes there gives the parse's result and position."""
    r.align(4)
    start = 4 + r.pos
    for block, names in _names_seen:
        if raw.startswith(block, start):
            r.pos += len(block)
            return list(names)
    names = r.strings()
    _names_seen.insert(0, (bytes(raw[start:4 + r.pos]), tuple(names)))
    del _names_seen[_NAMES_SEEN:]
    return names


# The counts of point 0 per (first point offset, n) seen lately: a message whose length and
# count words all match them needs no parse of point 0 (which would read those same counts).
_counts_seen: dict[tuple[int, int], tuple[int, ...]] = {}


def _point0_counts(r: CdrReader) -> tuple[int, ...]:
    """The field lengths of the first point, parsed (ValueError on truncated data)."""
    counts = []
    for _ in TRAJECTORY_FIELDS:
        c = r.u32()
        if c > r.remaining // 8:
            raise ValueError(f"point 0 claims {c} values, more than the message holds")
        counts.append(c)
        if c:
            r.align(8)
            r._take(8 * c)
    return tuple(counts)


def decode_trajectory(data) -> Trajectory:
    """Inverse of encode_trajectory for any JointTrajectory whose points all have the same
    field lengths. ValueError (naming the problem) on truncated or irregular data."""
    raw = data if isinstance(data, (bytes, bytearray)) else bytes(data)
    r = CdrReader(raw)
    stamp_ns = r.time()
    frame_id = r.string()
    names = _joint_names(r, raw)
    n = r.u32()
    first = r.pos
    empty = np.empty((n, 0))
    if n == 0:
        return Trajectory(stamp_ns, frame_id, names, np.empty(0, np.int64), empty, empty, empty, empty)
    n_bytes = len(raw) - 4
    words = np.frombuffer(raw, dtype="<u4", offset=4, count=n_bytes // 4)
    plan = None
    counts = _counts_seen.get((first, n))
    if counts is not None:
        with contextlib.suppress(ValueError):
            plan = _checked_plan(first, n, counts, words, n_bytes)
    if plan is None:
        counts = _point0_counts(r)
        plan = _checked_plan(first, n, counts, words, n_bytes)
        if len(_counts_seen) >= 256:
            _counts_seen.clear()
        _counts_seen[(first, n)] = counts
    doubles = np.frombuffer(raw, dtype="<f8", offset=4, count=n_bytes // 8)
    out = [doubles.take(plan.data_idx[k]) if c else empty for k, c in enumerate(counts)]
    offsets = words.take(plan.sec_idx).view("<i4").astype(np.int64) * _NS + words.take(plan.nsec_idx)
    return Trajectory(stamp_ns, frame_id, names, offsets, *out)


# --- small messages ---------------------------------------------------------------------------

def encode_joint_state(stamp_ns: int, names, position=(), velocity=(), effort=(), frame_id="") -> bytes:
    """sensor_msgs/JointState."""
    w = CdrWriter()
    w.header(stamp_ns, frame_id)
    w.strings(list(names))
    w.f64s(position)
    w.f64s(velocity)
    w.f64s(effort)
    return w.bytes()


def encode_clock(t_ns: int) -> bytes:
    """rosgraph_msgs/Clock."""
    w = CdrWriter()
    w.time(t_ns)
    return w.bytes()


def encode_header(stamp_ns: int, frame_id: str) -> bytes:
    """std_msgs/Header."""
    w = CdrWriter()
    w.header(stamp_ns, frame_id)
    return w.bytes()


def decode_header(data) -> tuple[int, str]:
    r = CdrReader(data)
    return r.time(), r.string()


def encode_string(text: str) -> bytes:
    """std_msgs/String."""
    w = CdrWriter()
    w.string(text)
    return w.bytes()


def decode_string(data) -> str:
    return CdrReader(data).string()


def marker_array_stamp_ns(data) -> int:
    """The stamp of a visualization_msgs/MarkerArray: its first marker's header.stamp (ValueError
    for an empty array)."""
    r = CdrReader(data)
    if r.u32() == 0:
        raise ValueError("an empty MarkerArray carries no stamp")
    return r.time()


def leading_stamp_ns(data) -> int:
    """The stamp of a message whose first field is a std_msgs/Header or builtin_interfaces/Time
    (JointTrajectory, JointState, Header, Clock, DiagnosticArray): the first 8 bytes."""
    return CdrReader(data).time()
