"""Writing a command's output file: checked before any work, written whole or not at all.

One policy for every output a user names (`simulate -o`, `review -o`, ...):

- an output that is one of the command's inputs is refused before anything is written, so no
  output ever replaces an input (os.path.samefile for existing files, resolved paths otherwise);
- the suffix must fit the content (`-o run.mcap`), the directory must exist, and an existing
  target must be a regular file (never a device such as /dev/full: renaming over it would replace
  the device node);
- the content goes to a temporary name in the same directory (``.NAME.PID.part``) that is renamed
  into place once complete, so a full disk or a kill never leaves a torn file under the final name;
- a failing write (ENOSPC, EIO, EROFS, EACCES, EFBIG) is an OutputError: one line naming the file,
  exit code 1 (the environment failed, not the user's input, which is exit code 2).
"""

from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path

from .errors import UserError
from .user_file import refuse_non_regular

EXIT_ENVIRONMENT = 1
_TEMP_NAME = re.compile(r"^\.(?P<name>.+?)(?:\.\d+)?\.part$")


class OutputError(UserError):
    """An output could not be written (disk full, read-only, I/O error): exit code 1."""

    exit_code = EXIT_ENVIRONMENT


def temp_name(path) -> Path:
    """The temporary sibling an output is written to before the rename: .NAME.PID.part."""
    p = Path(path)
    return p.with_name(f".{p.name}.{os.getpid()}.part")


def final_name(path) -> str:
    """The file name an output will have once renamed: NAME for the project's .NAME[.PID].part."""
    name = Path(path).name
    while (m := _TEMP_NAME.match(name)) is not None:    # a temporary of a temporary: both go
        name = m.group("name")
    return name


def _same(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:             # one of them does not exist: compare where they would be
        return a.resolve() == b.resolve()


def refuse_inputs(path, option: str, inputs) -> None:
    """UserError when `path` is (or would replace) one of `inputs` (None entries ignored)."""
    p = Path(path)
    for src in inputs:
        if src is not None and _same(p, Path(src)):
            raise UserError(f"{option} {str(p)!r} is an input of this command ({str(src)!r}): "
                            f"an output never replaces an input, choose another name")


def check_output(path, option: str, *, inputs=(), suffix: str | None = None) -> Path:
    """`path` as a Path once it is fit to be written by temp + rename; else one UserError.

    option: how the user gave it (e.g. '-o'); inputs: the command's input paths (None entries
    ignored); suffix: the required extension (e.g. '.mcap'), case-insensitive."""
    p = Path(path)
    if suffix is not None and p.suffix.lower() != suffix:
        raise UserError(f"{option} {str(p)!r} must end in {suffix}")
    refuse_inputs(p, option, inputs)
    parent = p.parent
    if not parent.is_dir():
        raise UserError(f"{option} {str(p)!r}: directory {str(parent)!r} does not exist")
    try:
        st = os.stat(p)
    except FileNotFoundError:
        return p
    except OSError as exc:
        raise OutputError(f"cannot write {str(p)!r}: {exc.strerror}") from None
    refuse_non_regular(st, f"{option} {str(p)!r}")
    return p


def _fsync_dir(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_output(path):
    """Yield the temporary path to write; on success fsync and rename it to `path`, on any
    error remove it (nothing under the final name). OSError becomes OutputError naming `path`."""
    p = Path(path)
    tmp = temp_name(p)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, p)
        with contextlib.suppress(OSError):     # durability of the rename; not every fs allows it
            _fsync_dir(p.parent)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        err = _os_error(exc)
        if err is not None:      # named as the user will look for it, not by a temporary name
            shown = p.with_name(final_name(p))
            raise OutputError(f"cannot write {str(shown)!r}: {err.strerror or err}") from None
        raise


def _os_error(exc: BaseException) -> OSError | None:
    """The OSError behind exc: itself, or the cause a UserError kept (e.g. the MCAP writer's open)."""
    if isinstance(exc, OSError):
        return exc
    if isinstance(exc, UserError) and not isinstance(exc, OutputError) and isinstance(exc.__cause__, OSError):
        return exc.__cause__
    return None
