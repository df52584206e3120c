"""The one MCAP reader of the project (fatigue replay, review, player node): every record in
file order with every CRC the file carries checked, and one policy for broken files.

- A record whose CRC does not match (a chunk's uncompressed CRC, the data-section CRC at
  DataEnd), a chunk that does not decompress or a record that does not parse: the file is
  damaged, a UserError naming it, always; nothing of it is used (garbage never reaches an
  analysis, a plot or a topic).
- A file that ends before its footer (a recorder killed without closing): truncated. A UserError
  unless the caller allows truncation; then the complete records before the break are returned
  and `truncated` is set, and the caller says how many messages it used.

MCAP format: https://mcap.dev/spec (records, chunk CRC32 of the uncompressed data, DataEnd CRC
of the data section). The whole file is read into memory: run files are a few MB.
"""

import os
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import EndOfFile, InvalidMagic
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from . import cdr, topics
from .errors import UserError
from .run_info import parse_run_info
from .user_file import checked_regular_file

MAGIC = b"\x89MCAP0\r\n"
MAX_MCAP_BYTES = 1 << 34          # 16 GiB: far beyond a run file, refuses a runaway one at once


@dataclass
class McapRecords:
    """What read_mcap found: schemas and channels by id, the messages of the wanted topics in
    file order, the metadata records by name, and whether the file broke off (truncated)."""

    path: Path
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)          # mcap.records.Message
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    truncated: bool = False

    def topic(self, message) -> str:
        return self.channels[message.channel_id].topic

    def schema(self, message):
        return self.schemas.get(self.channels[message.channel_id].schema_id)

    def of_topic(self, topic: str) -> list:
        return [m for m in self.messages if self.topic(m) == topic]

    def in_log_time_order(self) -> list:
        """The messages sorted by log time (stable: file order among equal times)."""
        return sorted(self.messages, key=lambda m: m.log_time)

    def run_records(self) -> tuple[dict[str, dict[str, str]], str]:
        """(the run metadata records topics.META_RUN / topics.META_POINTS, where they came from):
        the file's metadata records; when those are missing (a recorder killed before closing
        writes none) the last run description on topics.RUN_INFO carries the same records."""
        if topics.META_POINTS in self.metadata:
            return {k: self.metadata.get(k, {}) for k in (topics.META_RUN, topics.META_POINTS)}, "metadata"
        for message in reversed(self.of_topic(topics.RUN_INFO)):
            try:
                info = parse_run_info(cdr.decode_string(message.data))
            except ValueError:
                continue
            run = info.get(topics.META_RUN) if isinstance(info.get(topics.META_RUN), dict) else {}
            return {topics.META_RUN: {str(k): str(v) for k, v in run.items()},
                    topics.META_POINTS: {str(k): str(v) for k, v in info[topics.META_POINTS].items()}}, "run_info"
        return {topics.META_RUN: self.metadata.get(topics.META_RUN, {}), topics.META_POINTS: {}}, "none"


def read_mcap(path, wanted=None, *, allow_truncated: bool = False, what: str = "",
              hint: str = "allow truncated files to use the intact part") -> McapRecords:
    """All records of the MCAP at path, CRC-checked (see the module docstring).

    wanted: the topics whose messages are kept (None = all; topics.RUN_INFO is always kept, for
    run_records). UserError for a missing, non-regular, empty or non-MCAP file, a damaged one,
    and a truncated one unless allow_truncated: that message counts the intact messages of
    `what` (a topic; default the wanted ones) and ends with `hint`."""
    if not os.path.lexists(path):
        raise UserError(f"cannot open MCAP file {str(path)!r}: no such file")
    p = checked_regular_file(path, "MCAP", max_bytes=MAX_MCAP_BYTES)
    if p.stat().st_size == 0:
        raise UserError(f"{p} is empty")
    keep = None if wanted is None else set(wanted) | {topics.RUN_INFO}
    out = McapRecords(path=p)
    footer = False
    with open(p, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise UserError(f"{p} is not an MCAP file (bad magic)")
        f.seek(0)
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Message):
                    ch = out.channels.get(record.channel_id)
                    if ch is not None and (keep is None or ch.topic in keep):
                        out.messages.append(record)
                elif isinstance(record, Channel):
                    out.channels[record.id] = record
                elif isinstance(record, Schema):
                    out.schemas[record.id] = record
                elif isinstance(record, Metadata):
                    out.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    footer = True
        except EndOfFile:
            out.truncated = True                      # the file ends inside a record: cut short
        except InvalidMagic:
            out.truncated = not footer                 # (no closing magic after the footer)
            if footer:
                raise UserError(f"{p} is damaged: no closing MCAP magic after the footer") from None
        except Exception as exc:  # noqa: BLE001 - a CRC mismatch, an undecompressable chunk, a garbled record
            raise UserError(f"{p} is damaged (a CRC mismatch or a garbled record): {exc}; "
                            f"none of it is used") from None
    if not footer:
        out.truncated = True
    if out.truncated and not allow_truncated:
        counted = [m for m in out.messages if (out.topic(m) == what if what else
                                               wanted is None or out.topic(m) in wanted)]
        label = f"{what.rsplit('/', 1)[-1]} " if what else ""
        raise UserError(f"{p} is not a complete MCAP file, truncated (or damaged): {len(counted)} {label}"
                        f"messages are intact; {hint}")
    return out
