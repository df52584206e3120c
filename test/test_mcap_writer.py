"""flexrobot_common.mcap_writer.McapFile, the project's chunked MCAP file layout: the bytes the
`mcap` package's reference writer produces at the same zstd level, the level a real argument,
and nothing of the `mcap` package patched (importing the project used to swap
mcap.writer.zstandard for the whole process)."""

import io

import mcap.writer
import numpy as np
import pytest
import zstandard
from mcap.reader import make_reader

import flexrobot_sim.bag  # noqa: F401  (what used to patch mcap.writer on import)
from flexrobot_common.mcap_writer import McapFile, Ros2McapWriter


def _messages(n=3000, seed=0) -> list[bytes]:
    rng = np.random.default_rng(seed)
    return [np.cumsum(rng.normal(size=64)).round(3).tobytes() for _ in range(n)]


def _write(writer, messages) -> None:
    writer.start(profile="ros2", library="probe")
    schema = writer.register_schema(name="a/msg/B", encoding="ros2msg", data=b"float64[] x")
    channels = [writer.register_channel(topic=f"/t{k}", message_encoding="cdr", schema_id=schema,
                                        metadata={"k": str(k)}) for k in range(3)]
    for i, data in enumerate(messages):
        writer.add_message(channel_id=channels[i % 3], log_time=1000 * i, data=data, publish_time=1000 * i)
        if i == len(messages) // 2:
            writer.add_metadata("half", {"i": str(i)})
    writer.add_metadata("end", {"n": str(len(messages))})
    writer.finish()


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_layout_equals_the_reference_writer(compression):
    """At zstd's default level 3 (the only one mcap.writer.Writer has), same chunking, indexes,
    summary and CRCs: the two files are equal byte for byte."""
    messages = _messages()
    ours, ref = io.BytesIO(), io.BytesIO()
    _write(McapFile(ours, chunk_size=16384, compression=compression, zstd_level=3), messages)
    kind = {"zstd": mcap.writer.CompressionType.ZSTD, "lz4": mcap.writer.CompressionType.LZ4,
            "none": mcap.writer.CompressionType.NONE}[compression]
    _write(mcap.writer.Writer(ref, chunk_size=16384, compression=kind), messages)
    assert ours.getvalue() == ref.getvalue()
    ours.seek(0)
    reader = make_reader(ours)
    assert [m.data for _, _, m in reader.iter_messages(log_time_order=False)] == messages
    assert len(reader.get_summary().chunk_indexes) > 3


def test_zstd_level_is_an_argument_and_nothing_is_patched(tmp_path):
    assert mcap.writer.zstandard is zstandard                     # the module, not a stand-in
    messages = _messages(2000, seed=1)
    sizes = {}
    for level in (1, 19):
        buf = io.BytesIO()
        _write(McapFile(buf, chunk_size=1 << 20, zstd_level=level), messages)
        sizes[level] = len(buf.getvalue())
        buf.seek(0)
        assert [m.data for _, _, m in make_reader(buf).iter_messages()] == messages
    assert sizes[19] < sizes[1]
    path = tmp_path / "level.mcap"
    with Ros2McapWriter(path, zstd_level=7) as bag:
        bag.add_topic("/flexrobot/run_info", "std_msgs/msg/String")
        bag.write("/flexrobot/run_info", b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00", 5)
    with open(path, "rb") as f:
        chunk = next(iter(make_reader(f).get_summary().chunk_indexes))
    assert chunk.compression == "zstd"
