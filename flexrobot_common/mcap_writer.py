"""The project's one MCAP writer, as rosbag2 writes (recorder node, `flexrobot simulate -o`, the
design study).

Written as rosbag2's MCAP storage plugin (Jazzy, rosbag2 0.26) writes: header profile ``ros2``;
one ``ros2msg`` schema per type holding the complete concatenated definition (top-level .msg,
then each dependency after a line of 80 '=' and ``MSG: pkg/Type``, as
rosbag2_cpp's LocalMessageDefinitionSource builds it); message encoding ``cdr``; channel
metadata ``offered_qos_profiles`` (the YAML string of rosbag2_storage's QoS serialisation,
version 9) and ``topic_type_hash`` (RIHS01 hash from the interface package's .json); a
``rosbag2`` metadata record with ``serialized_metadata`` (the BagMetadata YAML) written at
close; compressed chunks with message indexes and the full summary section.

The file layout (McapFile) follows the MCAP spec (https://mcap.dev/spec) with the record
classes of the `mcap` package; it is ours rather than mcap.writer.Writer because that one
compresses at zstd's default level 3 with no way to choose another: here the level is an
argument (ZSTD_LEVEL by default), per writer, and nothing of the `mcap` package is patched.
"""

import functools
import json
import os
import re
import struct
import sys
import zlib
from pathlib import Path

import lz4.frame
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from flexrobot_common.yaml_file import dump_yaml, parse_yaml

from .errors import UserError
from .mcap_reader import MAGIC
from .output_file import final_name

ROS_DISTRO = "jazzy"
BAG_METADATA_VERSION = 9
DELIMITER = "=" * 80 + "\n"
_INFINITE = {"sec": 9223372036, "nsec": 854775807}      # RMW_DURATION_INFINITE as rosbag2 writes it
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
               "int32", "uint32", "int64", "uint64", "string"}
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")   # rosbag2's MSG_FIELD_TYPE_REGEX


# --- interface definitions from the installed share directories -------------------------------

def _share_roots() -> list[Path]:
    roots = [Path(p) / "share" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    roots.append(Path(sys.prefix) / "share")          # the ROS wheels install share/ into the venv
    return roots


def _interface_file(type_name: str, suffix: str) -> Path:
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3:
        raise UserError(f"message type {type_name!r} is not pkg/msg/Type")
    pkg, ns, name = parts
    for root in _share_roots():
        path = root / pkg / ns / f"{name}{suffix}"
        if path.exists():
            return path
    raise UserError(f"no {suffix} definition of {type_name!r} under {[str(r) for r in _share_roots()]}")


@functools.lru_cache(maxsize=64)
def message_definition(type_name: str) -> str:
    """The complete ros2msg definition of a type: its .msg, then every dependency, depth first in
    sorted order, each once, after the 80 '=' line and ``MSG: <name as written in the field>``."""
    seen: set[str] = set()

    def deps(text: str, package: str) -> list[str]:
        out = set()
        for m in _FIELD_TYPE.finditer(text):
            t = m.group(1)
            if t in _PRIMITIVES:
                continue
            out.add(t if "/" in t else f"{package}/{t}")
        return sorted(out)

    def full(name: str) -> str:
        text = _interface_file(name, ".msg").read_text()
        result = text
        for dep in deps(text, name.split("/")[0]):
            if dep not in seen:
                seen.add(dep)
                result += "\n" + DELIMITER + f"MSG: {dep}\n" + full(dep)
        return result

    return full(type_name)


@functools.lru_cache(maxsize=64)
def type_hash(type_name: str) -> str:
    """RIHS01 type description hash of a type (rosidl's .json next to the .msg)."""
    doc = json.loads(_interface_file(type_name, ".json").read_text())
    for entry in doc.get("type_hashes", []):
        if entry.get("type_name") == type_name:
            return entry["hash_string"]
    raise UserError(f"no type hash for {type_name!r}")


# --- QoS as rosbag2 serialises it -------------------------------------------------------------

def _duration(value) -> dict:
    if isinstance(value, dict):
        return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    ns = int(getattr(value, "nanoseconds", value))
    if ns >= 9223372036854775807 or ns < 0:
        return dict(_INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_dict(profile) -> dict:
    """rosbag2's QoS mapping (version 9: policy names as strings) from an rclpy QoSProfile, or a
    (partial) dict of the same keys, missing keys taking the sim publishers' values."""
    if isinstance(profile, dict):
        d = dict(SIM_PUBLISHER_QOS)
        d.update(profile)
        for key in ("deadline", "lifespan", "liveliness_lease_duration"):
            d[key] = _duration(d[key])
        return d

    def name(policy) -> str:
        return policy.name.lower()

    return {
        "history": name(profile.history),
        "depth": int(profile.depth),
        "reliability": name(profile.reliability),
        "durability": name(profile.durability),
        "deadline": _duration(profile.deadline),
        "lifespan": _duration(profile.lifespan),
        "liveliness": name(profile.liveliness),
        "liveliness_lease_duration": _duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def qos_profiles(profiles) -> list[dict]:
    """The QoS mappings of `profiles` (rclpy QoSProfile(s), rosbag2 QoS dict(s) or YAML string)."""
    if isinstance(profiles, str):
        return parse_yaml(profiles) or []
    if profiles is None:
        profiles = []
    elif isinstance(profiles, dict) or not isinstance(profiles, (list, tuple)):
        profiles = [profiles]
    return [qos_dict(p) for p in profiles]


def qos_yaml(profiles) -> str:
    """The ``offered_qos_profiles`` string: a YAML sequence of QoS mappings."""
    if isinstance(profiles, str):
        return profiles
    return dump_yaml(qos_profiles(profiles), sort_keys=False, default_flow_style=False)


# What DDS discovery reports for the sim node's publishers (reliable, keep all, volatile; see
# streams.py) and hence what a recorder writes: discovery carries no history kind or depth.
SIM_PUBLISHER_QOS = {
    "history": "unknown",
    "depth": 0,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": dict(_INFINITE),
    "lifespan": dict(_INFINITE),
    "liveliness": "automatic",
    "liveliness_lease_duration": dict(_INFINITE),
    "avoid_ros_namespace_conventions": False,
}


# --- the MCAP file ------------------------------------------------------------------------------

# A Message record: opcode, record length, then channel id, sequence, log time, publish time, data
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = 2 + 4 + 8 + 8
ZSTD_LEVEL = 1      # what rosbag2's MCAP plugin writes: mcap C++ CompressionLevel::Default = zstd 1
COMPRESSIONS = ("zstd", "lz4", "none")


class McapFile:
    """A chunked, indexed MCAP file on an open binary stream (spec: https://mcap.dev/spec).

    Schemas, channels and messages go into chunks of about chunk_size uncompressed bytes, each
    chunk compressed ("zstd" at zstd_level: on our float streams level 1 compresses as well as
    zstd's default 3, ratio 1.37 vs 1.38, at 4x the speed; "lz4"; or "none") and followed by
    its message indexes; metadata records go between chunks. finish() writes DataEnd, the
    summary (schemas, channels, statistics, chunk and metadata indexes, summary offsets), the
    footer with the summary CRC, and the closing magic."""

    def __init__(self, stream, *, chunk_size: int = 1 << 20, compression: str = "zstd", zstd_level: int = ZSTD_LEVEL):
        if compression not in COMPRESSIONS:
            raise UserError(f"unknown MCAP compression {compression!r} (zstd, lz4 or none)")
        self._stream = stream
        self._chunk_size = int(chunk_size)
        self._compression = compression
        self._zstd = zstandard.ZstdCompressor(level=int(zstd_level)) if compression == "zstd" else None
        self._out = RecordBuilder()                   # records waiting to be written to the stream
        self._chunk = RecordBuilder()                 # the chunk in progress (uncompressed)
        self._chunk_indexes: dict[int, MessageIndex] = {}
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_index: list[ChunkIndex] = []
        self._metadata_index: list[MetadataIndex] = []
        self._stats = Statistics(attachment_count=0, channel_count=0, channel_message_counts={}, chunk_count=0,
                                 message_count=0, message_end_time=0, message_start_time=0, metadata_count=0,
                                 schema_count=0)

    def start(self, profile: str, library: str) -> None:
        self._stream.write(MAGIC)
        Header(profile=profile, library=library).write(self._out)
        self._write_out()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas[schema.id] = schema
        self._stats.schema_count += 1
        schema.write(self._chunk)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata))
        self._channels[channel.id] = channel
        self._stats.channel_count += 1
        channel.write(self._chunk)
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int) -> None:
        stats = self._stats
        stats.message_start_time = log_time if stats.message_count == 0 else min(log_time, stats.message_start_time)
        stats.message_end_time = max(log_time, stats.message_end_time)
        stats.channel_message_counts[channel_id] = stats.channel_message_counts.get(channel_id, 0) + 1
        stats.message_count += 1
        if self._chunk_messages == 0:
            self._chunk_start = self._chunk_end = log_time
        else:
            self._chunk_start = min(self._chunk_start, log_time)
            self._chunk_end = max(self._chunk_end, log_time)
        index = self._chunk_indexes.get(channel_id)
        if index is None:
            index = self._chunk_indexes[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        index.records.append((log_time, self._chunk.count))
        self._chunk_messages += 1
        # the Message record (mcap.records.Message.write's bytes) in one pack: the recorder writes
        # every message it receives, and the record's field-by-field writes cost ~10 us each time
        self._chunk.write(_MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id, 0, log_time,
                                             publish_time))
        self._chunk.write(data)
        if self._chunk.count > self._chunk_size:
            self._finish_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._write_out()
        offset = self._stream.tell()
        self._stats.metadata_count += 1
        Metadata(name=name, metadata=data).write(self._out)
        self._metadata_index.append(MetadataIndex(offset=offset, length=self._out.count, name=name))
        self._write_out()

    def flush(self) -> None:
        """Close the chunk in progress (if it holds messages) and flush the stream (no fsync)."""
        self._finish_chunk()
        self._write_out()
        self._stream.flush()

    def _write_out(self) -> None:
        self._stream.write(self._out.end())

    def _compress(self, data: bytes) -> tuple[str, bytes]:
        if self._compression == "zstd":
            return "zstd", self._zstd.compress(data)
        if self._compression == "lz4":
            return "lz4", lz4.frame.compress(data)
        return "", data

    def _finish_chunk(self) -> None:
        if self._chunk_messages == 0:
            return
        self._stats.chunk_count += 1
        data = self._chunk.end()
        compression, packed = self._compress(data)
        chunk = Chunk(compression=compression, data=packed, message_start_time=self._chunk_start,
                      message_end_time=self._chunk_end, uncompressed_crc=zlib.crc32(data),
                      uncompressed_size=len(data))
        self._write_out()
        chunk_start = self._stream.tell()
        chunk.write(self._out)
        chunk_length = self._out.count
        self._write_out()
        index_start = self._stream.tell()
        offsets = {}
        for channel_id, index in self._chunk_indexes.items():
            offsets[channel_id] = index_start + self._out.count
            index.write(self._out)
        index_length = self._out.count
        self._write_out()
        self._chunk_index.append(ChunkIndex(
            message_start_time=chunk.message_start_time, message_end_time=chunk.message_end_time,
            chunk_start_offset=chunk_start, chunk_length=chunk_length, message_index_offsets=offsets,
            message_index_length=index_length, compression=compression, compressed_size=len(packed),
            uncompressed_size=len(data)))
        self._chunk_indexes = {}
        self._chunk_messages = 0

    def finish(self) -> None:
        """DataEnd, the summary section, the footer and the closing magic (the stream stays open)."""
        self._finish_chunk()
        DataEnd(data_section_crc=0).write(self._out)
        self._write_out()
        summary_start = self._stream.tell()
        summary = RecordBuilder()
        groups = ((Opcode.SCHEMA, list(self._schemas.values())), (Opcode.CHANNEL, list(self._channels.values())),
                  (Opcode.STATISTICS, [self._stats]), (Opcode.CHUNK_INDEX, self._chunk_index),
                  (Opcode.ATTACHMENT_INDEX, []), (Opcode.METADATA_INDEX, self._metadata_index))
        offsets = []
        for opcode, records in groups:
            start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=summary.count - start))
        offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(data)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offset_start), crc)
        self._stream.write(data)
        Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=crc).write(self._out)
        self._write_out()
        self._stream.write(MAGIC)


class Ros2McapWriter:
    """rosbag2-compatible MCAP file writer; write() takes the exact CDR bytes of a message."""

    def __init__(self, path, *, chunk_size: int = 1 << 20, compression: str = "zstd", zstd_level: int = ZSTD_LEVEL):
        self.path = Path(path)
        if compression not in COMPRESSIONS:
            raise UserError(f"unknown MCAP compression {compression!r} (zstd, lz4 or none)")
        try:
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise UserError(f"cannot write MCAP file {str(self.path)!r}: {exc.strerror}") from exc
        self._writer = McapFile(self._file, chunk_size=chunk_size, compression=compression, zstd_level=zstd_level)
        self._writer.start(profile="ros2", library="flexrobot rosbag2-compatible writer")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._topics: dict[str, dict] = {}
        self._start_ns: int | None = None
        self._end_ns = 0
        self._count = 0
        self._closed = False

    def add_topic(self, topic: str, type_name: str, qos=None) -> None:
        """Register a topic (once); qos: rclpy QoSProfile(s), rosbag2 QoS dict(s) or YAML string,
        the publishers' offered profiles. Default: the sim node's publisher QoS."""
        if topic in self._channels:
            return
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=message_definition(type_name).encode())
        profiles = qos_profiles(SIM_PUBLISHER_QOS if qos is None else qos)
        offered = qos if isinstance(qos, str) else qos_yaml(profiles)
        hash_ = type_hash(type_name)
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": offered, "topic_type_hash": hash_})
        self._topics[topic] = {"type": type_name, "qos": profiles, "hash": hash_,
                               "count": 0}

    @property
    def topics(self) -> dict[str, str]:
        return {t: info["type"] for t, info in self._topics.items()}

    def write(self, topic: str, cdr_bytes: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one message (exact CDR bytes) to a registered topic."""
        channel = self._channels.get(topic)
        if channel is None:
            raise KeyError(f"topic {topic!r} not registered (add_topic first)")
        log_time_ns = int(log_time_ns)
        self._writer.add_message(channel_id=channel, log_time=log_time_ns, data=bytes(cdr_bytes),
                                 publish_time=log_time_ns if publish_time_ns is None else int(publish_time_ns))
        self._topics[topic]["count"] += 1
        self._count += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
        self._end_ns = max(self._end_ns, log_time_ns)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A named metadata record (string -> string map)."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def flush(self) -> None:
        """Close the chunk in progress and push it to the OS (bounds the loss on a hard kill)."""
        self._writer.flush()

    def bag_metadata(self) -> dict:
        """rosbag2 BagMetadata (version 9) of what was written so far."""
        start = self._start_ns or 0
        duration = self._end_ns - start if self._count else 0
        return {
            "version": BAG_METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self._count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t, "type": info["type"], "serialization_format": "cdr",
                                    "offered_qos_profiles": info["qos"], "type_description_hash": info["hash"]},
                 "message_count": info["count"]}
                for t, info in self._topics.items()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [final_name(self.path)],
            "files": [{"path": final_name(self.path), "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": self._count}],
            "custom_data": {},
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> None:
        """Write the rosbag2 metadata record and the summary; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.add_metadata("rosbag2", {
                "serialized_metadata": dump_yaml(self.bag_metadata(), sort_keys=False)})
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


__all__ = ["McapFile", "Ros2McapWriter", "SIM_PUBLISHER_QOS", "ZSTD_LEVEL", "message_definition", "qos_dict",
           "qos_yaml", "type_hash"]
