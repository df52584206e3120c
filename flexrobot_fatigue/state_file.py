"""Durable, atomic persistence of one JSON document (the lifetime monitor's state).

save_state writes the whole document to a temporary file in the same directory, fsyncs it,
renames it over the target (os.replace: atomic on POSIX) and fsyncs the directory, so after a
crash or kill -9 at any instant the path holds either the previous or the new document, never a
mix, and a completed save survives a power loss. The document carries a SHA-256 of its payload,
so damage from outside (a truncated copy, a hand edit gone wrong) is detected on load instead of
being trusted.

Why not SQLite: the state is one small document replaced as a whole after every update; a
rename is the atomic primitive for that, the file stays human-readable JSON, and no schema or
journal mode has to be managed. SQLite would earn its keep for incremental updates of large
state, which this is not (rainflow residues stay short).
"""

import hashlib
import json
import os
from pathlib import Path

from flexrobot_common.errors import UserError
from flexrobot_common.user_file import read_user_text

FORMAT = "flexrobot.state"


def _digest(payload: str) -> str:
    return hashlib.sha256(payload.encode()).hexdigest()


def save_state(path, state: dict) -> None:
    """Atomically and durably replace the JSON document at path with state."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    payload = json.dumps(state, sort_keys=True, separators=(",", ":"))
    doc = json.dumps({"format": FORMAT, "sha256": _digest(payload), "state": json.loads(payload)},
                     sort_keys=True, separators=(",", ":"))
    tmp = p.with_name(f".{p.name}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        view = memoryview(doc.encode())
        while view:
            view = view[os.write(fd, view):]
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, p)
    dfd = os.open(p.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def check_writable(path) -> None:
    """At start, before any work: save_state will be able to write next to path (the directory
    exists or can be made, and a file can be created in it); UserError naming the path
    otherwise, so a read-only location fails at once instead of at the first save."""
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        probe = p.with_name(f".{p.name}.probe.{os.getpid()}")
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise UserError(f"state file {str(p)!r} cannot be written ({exc.strerror}: "
                        f"{exc.filename or p.parent})") from None


def load_state(path) -> dict | None:
    """The saved state, or None when there is none yet; UserError when the file is damaged or
    is no file to read (user_file.read_user_text: a regular file of bounded size, UTF-8)."""
    p = Path(path)
    if not os.path.lexists(p):
        return None
    text = read_user_text(p, "state")
    try:
        doc = json.loads(text)
        state = doc["state"]
        ok = doc.get("format") == FORMAT and doc.get("sha256") == _digest(
            json.dumps(state, sort_keys=True, separators=(",", ":")))
    except (json.JSONDecodeError, KeyError, TypeError):
        ok = False
    if not ok:
        raise UserError(f"state file {str(p)!r} is damaged (not a flexrobot state document or checksum "
                        f"mismatch); move it away to start a new service life")
    return state
