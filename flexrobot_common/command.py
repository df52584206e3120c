"""How a `flexrobot` subcommand ends: its exit code, one error line, never a traceback.

- UserError (bad input) -> `flexrobot: error: ...`, exit 2;
- OutputError (an output or stdout could not be written: disk full, read-only, I/O error)
  -> one line, exit 1 (the environment failed, not the input);
- stdout closed by the reader (`flexrobot simulate --json | head -c 1`) -> quiet, exit 141
  (128 + SIGPIPE, what coreutils report in a pipeline);
- Ctrl-C -> `flexrobot: interrupted`, exit 130.
"""

import errno
import os
import sys

from .errors import UserError
from .output_file import OutputError

EXIT_USAGE = 2
EXIT_ENVIRONMENT = 1
EXIT_BROKEN_PIPE = 128 + 13
EXIT_INTERRUPTED = 130


def fail(message: str, code: int = EXIT_USAGE) -> int:
    """Print the one error line; return `code`."""
    try:
        print(f"flexrobot: error: {message}", file=sys.stderr, flush=True)
    except OSError:      # stderr gone as well: the exit code is all that is left
        pass
    return code


def _silence_stdout() -> None:
    """Point fd 1 at /dev/null so the interpreter's final flush cannot fail a second time."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


class StdoutError(OSError):
    """Writing the command's standard output failed (disk full, I/O error)."""


class StdoutClosed(BrokenPipeError):
    """The reader of the command's standard output went away (`| head`)."""


def stdout_closed() -> None:
    """For writers that catch BrokenPipeError themselves (rich's Console.on_broken_pipe)."""
    raise StdoutClosed(errno.EPIPE, os.strerror(errno.EPIPE))


class _GuardedStdout:
    """Stands in for sys.stdout while a subcommand runs, so a failed write to it is told apart
    from a failed write to a file (both are a bare OSError otherwise)."""

    def __init__(self, stream):
        self._stream = stream

    def _guard(self, fn, *args):
        try:
            return fn(*args)
        except BrokenPipeError as exc:
            raise StdoutClosed(exc.errno, exc.strerror) from None
        except OSError as exc:
            raise StdoutError(exc.errno, exc.strerror) from None

    def write(self, text):
        return self._guard(self._stream.write, text)

    def flush(self):
        return self._guard(self._stream.flush)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def run_command(func, args) -> int:
    """Run a subcommand's func(args) and map how it ended to one line and an exit code; stdout
    is flushed inside, so a write error surfaces here and not at interpreter shutdown."""
    real = sys.stdout
    sys.stdout = _GuardedStdout(real)
    try:
        code = int(func(args) or 0)
        sys.stdout.flush()
        return code
    except StdoutClosed:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except StdoutError as exc:
        _silence_stdout()
        return fail(f"cannot write to standard output: {exc.strerror}", EXIT_ENVIRONMENT)
    except OutputError as exc:
        return fail(str(exc), EXIT_ENVIRONMENT)
    except UserError as exc:
        return fail(str(exc))
    except (FileNotFoundError, PermissionError, IsADirectoryError, NotADirectoryError) as exc:
        return fail(f"cannot open {exc.filename!r}: {exc.strerror}" if exc.filename else str(exc))
    except KeyboardInterrupt:
        print("flexrobot: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        sys.stdout = real
