"""Reading a user's text file (robot, study, materials, parameters, CSV, state) safely.

One rule for every file a user names: it must be a regular file of bounded size, so a device
(/dev/zero), a FIFO or a runaway file is refused at once with one line instead of being read
until memory runs out.
"""

import os
import stat
from pathlib import Path

from .errors import UserError

MAX_TEXT_BYTES = 8 << 20      # YAML/JSON/state files: a few MB is already far beyond any real one
MAX_TABLE_BYTES = 1 << 30     # CSV stress histories may be long
MAX_RECORDING_BYTES = 1 << 40  # MCAP runs are read chunk by chunk: only devices and FIFOs are refused


def refuse_non_regular(st: os.stat_result, name: str) -> None:
    """One UserError '<name> is a directory' or '<name> is not a regular file (...)' unless `st`
    (os.stat of an existing path) is a regular file; name: how messages name it."""
    if stat.S_ISDIR(st.st_mode):
        raise UserError(f"{name} is a directory")
    if not stat.S_ISREG(st.st_mode):
        raise UserError(f"{name} is not a regular file (a device, pipe or socket)")


def checked_regular_file(path, what: str, *, max_bytes: int = MAX_TEXT_BYTES) -> Path:
    """`path` as a Path after checking it is an existing regular file of at most `max_bytes`;
    otherwise one UserError naming it as '<what> file'."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise UserError(f"{what} file {str(p)!r} not found") from None
    except OSError as exc:
        raise UserError(f"cannot read {what} file {str(p)!r}: {exc.strerror}") from None
    refuse_non_regular(st, f"{what} file {str(p)!r}")
    if st.st_size > max_bytes:
        raise UserError(f"{what} file {str(p)!r} is {st.st_size / 2**20:.1f} MiB, more than the "
                        f"{max_bytes / 2**20:.0f} MiB a {what} file may have")
    return p


def read_user_text(path, what: str, *, max_bytes: int = MAX_TEXT_BYTES, encoding: str = "utf-8") -> str:
    """The text of a user's file, checked by checked_regular_file; read at most max_bytes + 1
    bytes, so a file that grows while it is read cannot run away either."""
    p = checked_regular_file(path, what, max_bytes=max_bytes)
    try:
        with open(p, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise UserError(f"cannot read {what} file {str(p)!r}: {exc.strerror}") from None
    if len(data) > max_bytes:
        raise UserError(f"{what} file {str(p)!r} is larger than the {max_bytes / 2**20:.0f} MiB "
                        f"a {what} file may have")
    try:
        return data.decode(encoding)
    except UnicodeDecodeError:
        raise UserError(f"{what} file {str(p)!r} is not UTF-8 text") from None
