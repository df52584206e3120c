"""Environment variables set for a while (for a library or a child process that reads them at
start), then put back as they were."""

import contextlib
import os


@contextlib.contextmanager
def environ_restored(keys):
    """Yields {key: value on entry, None if unset}; on exit each of `keys` is again as it was
    (an unset one unset), whatever the body set."""
    saved = {k: os.environ.get(k) for k in keys}
    try:
        yield saved
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
