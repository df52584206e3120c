"""The one rosbag2-compatible MCAP writer of the project (recorder node, `flexrobot simulate -o`,
the design study).

Written as rosbag2's MCAP storage plugin (Jazzy, rosbag2 0.26) writes: header profile ``ros2``;
one ``ros2msg`` schema per type holding the complete concatenated definition (top-level .msg,
then each dependency after a line of 80 '=' and ``MSG: pkg/Type``, as
rosbag2_cpp's LocalMessageDefinitionSource builds it); message encoding ``cdr``; channel
metadata ``offered_qos_profiles`` (the YAML string of rosbag2_storage's QoS serialisation,
version 9) and ``topic_type_hash`` (RIHS01 hash from the interface package's .json); a
``rosbag2`` metadata record with ``serialized_metadata`` (the BagMetadata YAML) written at
close; zstd-compressed chunks and full summary indexes (mcap's writer).
"""

import functools
import json
import os
import re
import sys
from pathlib import Path

import mcap.writer
import yaml
import zstandard
from mcap.writer import CompressionType, Writer

from flexrobot_common.errors import UserError
from flexrobot_common.output_file import atomic_output, final_name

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


def qos_yaml(profiles) -> str:
    """The ``offered_qos_profiles`` string: a YAML sequence of QoS mappings."""
    if isinstance(profiles, str):
        return profiles
    if profiles is None:
        profiles = []
    elif isinstance(profiles, dict) or not isinstance(profiles, (list, tuple)):
        profiles = [profiles]
    return yaml.safe_dump([qos_dict(p) for p in profiles], sort_keys=False, default_flow_style=False)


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


# --- the writer -------------------------------------------------------------------------------

ZSTD_LEVEL = 1      # what rosbag2's MCAP plugin writes: mcap C++ CompressionLevel::Default = zstd 1


class _ZstdAtLevel:
    """Stands in for the zstandard module inside mcap.writer, which calls zstandard.compress(data)
    at zstd's default level 3: on our float streams level 1 compresses as well (ratio 1.37 vs
    1.38) at 4x the speed, and compression was most of the recorder's cost per message."""

    def __init__(self, level: int):
        self.level = level

    def compress(self, data: bytes) -> bytes:
        return zstandard.ZstdCompressor(level=self.level).compress(data)   # one per chunk: thread-safe


mcap.writer.zstandard = _ZstdAtLevel(ZSTD_LEVEL)

class Ros2McapWriter:
    """rosbag2-compatible MCAP file writer; write() takes the exact CDR bytes of a message."""

    def __init__(self, path, *, chunk_size: int = 1 << 20, compression: str = "zstd"):
        self.path = Path(path)
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in comp:
            raise UserError(f"unknown MCAP compression {compression!r} (zstd, lz4 or none)")
        try:
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise UserError(f"cannot write MCAP file {str(self.path)!r}: {exc.strerror}") from exc
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=comp[compression])
        self._writer.start(profile="ros2", library="flexrobot rosbag2-compatible writer (mcap python)")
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
        offered = qos_yaml(SIM_PUBLISHER_QOS if qos is None else qos)
        hash_ = type_hash(type_name)
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": offered, "topic_type_hash": hash_})
        self._topics[topic] = {"type": type_name, "qos": yaml.safe_load(offered) or [], "hash": hash_,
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
                "serialized_metadata": yaml.safe_dump(self.bag_metadata(), sort_keys=False)})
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


def write_run_mcap(path, result, *, batch_size: int | None = None) -> None:
    """Write a SimResult as the MCAP the sim node + recorder node produce: the topics of
    topics.SIM_TOPICS with the same types and message bytes (streams.py), log time = sim time
    of each message, and the run metadata records topics.META_RUN / topics.META_POINTS.
    batch_size: samples per message (default streams.DEFAULT_BATCH, the sim node's default).
    Written to .NAME.PID.part and renamed (output_file.atomic_output); a failing write is an
    OutputError naming `path`, with nothing left under it."""
    from flexrobot_sim import streams

    enc = streams.SimStreamEncoder.from_result(result, batch_size=batch_size or streams.DEFAULT_BATCH)
    with atomic_output(path) as tmp, Ros2McapWriter(tmp) as bag:     # a full disk leaves no torn run
        for topic, type_name in streams.published_topics().items():
            bag.add_topic(topic, type_name, streams.publisher_qos_dict(topic))
        for msg in enc.run_info_messages(result, final=False):
            bag.write(msg.topic, msg.data, msg.log_time_ns)
        for msg in enc.encode(result, final=True):
            bag.write(msg.topic, msg.data, msg.log_time_ns)
        for msg in enc.run_info_messages(result, final=True, t_task_s=result.t_task_s, J_osc_m=result.J_osc_m):
            bag.write(msg.topic, msg.data, msg.log_time_ns)
        for name, data in streams.run_metadata(result).items():
            bag.add_metadata(name, data)


__all__ = ["Ros2McapWriter", "message_definition", "qos_dict", "qos_yaml", "type_hash",
           "write_run_mcap", "SIM_PUBLISHER_QOS"]
