"""Where a review recording goes: an .rrd file, a spawned viewer, a viewer at an address, or several.

rerun writes one store per file sink; a study is several recordings (the overview and each run),
so they are written to separate files and merged with the rerun CLI's `rrd merge`, which keeps
the stores apart (each one selectable in the viewer).
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import time
import uuid
from pathlib import Path

import rerun as rr

from flexrobot_fatigue.errors import UserError

DEFAULT_PORT = 9876


def rerun_executable() -> str:
    """The rerun CLI bundled with the rerun-sdk wheel (the one matching the SDK)."""
    import rerun_cli

    path = Path(rerun_cli.__file__).with_name("rerun")
    if not path.exists():
        raise UserError(f"the rerun viewer binary is missing at {str(path)!r}; reinstall rerun-sdk")
    return str(path)


def grpc_url(address: str | int | None) -> str:
    """A viewer proxy URL from a URL, 'host:port', ':port' or a port number (None: the default)."""
    if address is None or address == "":
        return f"rerun+http://127.0.0.1:{DEFAULT_PORT}/proxy"
    a = str(address).strip()
    if re.fullmatch(r"rerun(\+https?)?://.+", a):
        return a if a.rstrip("/").endswith("/proxy") else a.rstrip("/") + "/proxy"
    m = re.fullmatch(r"(?:([\w.\-]+|\[[0-9a-fA-F:]+\])?:)?(\d{1,5})", a)
    if not m or not 0 < int(m.group(2)) < 65536:
        raise UserError(f"--connect: {address!r} is not a viewer address (PORT, HOST:PORT or rerun+http://HOST:PORT/proxy)")
    return f"rerun+http://{m.group(1) or '127.0.0.1'}:{int(m.group(2))}/proxy"


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def spawn_viewer(port: int = DEFAULT_PORT, wait_s: float = 10.0) -> str:
    """Start a native viewer listening on `port` (if none listens there yet); returns its URL."""
    # rr.spawn is a no-op without an enabled recording to go with it; this one only enables the call
    probe = rr.RecordingStream("flexrobot_spawn", recording_id=uuid.uuid4().hex)
    rr.spawn(port=port, connect=False, executable_path=rerun_executable(), recording=probe)
    deadline = time.monotonic() + wait_s
    while not _listening(port):
        if time.monotonic() > deadline:
            raise UserError(f"--spawn: no rerun viewer came up on port {port} (no display? write a file with "
                            f"-o and open it elsewhere, or --connect to a running viewer)")
        time.sleep(0.1)
    return grpc_url(port)


def new_recording(app_id: str, name: str, *, recording_id: str | None = None) -> rr.RecordingStream:
    rec = rr.RecordingStream(app_id, recording_id=recording_id or uuid.uuid4().hex)
    rec.send_recording_name(name)
    return rec


def attach(rec: rr.RecordingStream, *, path: Path | None, url: str | None, blueprint) -> None:
    """Send `rec` to the file and/or the viewer, with `blueprint` as its default layout."""
    sinks = []
    if path is not None:
        sinks.append(rr.FileSink(str(path)))
    if url is not None:
        sinks.append(rr.GrpcSink(url))
    if not sinks:
        raise UserError("nowhere to send the recording: give -o FILE, --spawn or --connect ADDR")
    rec.set_sinks(*sinks, default_blueprint=blueprint)


def finish(rec: rr.RecordingStream) -> None:
    """Flush everything and close the sinks (the file gets its footer); a viewer that cannot be
    reached is a UserError naming it."""
    try:
        rec.flush()
    except RuntimeError as exc:
        raise UserError(f"the recording could not be sent: {str(exc).splitlines()[0]}") from None
    finally:
        rec.disconnect()


def merge_rrd(parts: list[Path], out: Path) -> None:
    """Merge .rrd files into one, keeping each recording a separate store (rerun rrd merge)."""
    tmp = out.with_name(f".{out.name}.part")
    done = subprocess.run([rerun_executable(), "rrd", "merge", *map(str, parts), "-o", str(tmp)],
                          capture_output=True, text=True, env={**os.environ, "RUST_LOG": "warn"})
    if done.returncode != 0:
        tmp.unlink(missing_ok=True)
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["(no output)"]
        raise RuntimeError(f"rerun rrd merge failed ({done.returncode}): {tail[0]}")
    os.replace(tmp, out)
