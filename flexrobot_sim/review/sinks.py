"""Where a review recording goes: an .rrd file, a spawned viewer, a viewer at an address, or several.

rerun writes one store per file sink; a study is several recordings (the overview and each run),
so they are written to separate files and merged with the rerun CLI's `rrd merge`, which keeps
the stores apart (each one selectable in the viewer).
"""

from __future__ import annotations

import contextlib
import os
import re
import socket
import subprocess
import time
import uuid
from pathlib import Path
from urllib.parse import urlsplit

import rerun as rr
import rerun_cli

from flexrobot_common.errors import UserError
from flexrobot_common.output_file import OutputError, final_name

DEFAULT_PORT = 9876


def rerun_executable() -> str:
    """The rerun CLI bundled with the rerun-sdk wheel (the one matching the SDK)."""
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


VIEWER_CONNECT_TIMEOUT_S = 3.0


def viewer_host_port(url: str) -> tuple[str, int]:
    """(host, port) of a rerun+http(s)://HOST[:PORT]/proxy URL (port default: 80 / 443)."""
    parts = urlsplit(re.sub(r"^rerun\+?", "", url) if not url.startswith("rerun://") else "http" + url[5:])
    try:
        port = parts.port
    except ValueError:
        raise UserError(f"viewer address {url!r} has no valid port") from None
    if not parts.hostname:
        raise UserError(f"viewer address {url!r} names no host")
    return parts.hostname, port if port is not None else (443 if parts.scheme == "https" else 80)


_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])   # + empty SETTINGS


def _http2_settings(conn: socket.socket) -> str | None:
    """None when the peer answers the HTTP/2 preface with a SETTINGS frame (RFC 9113 3.4), as the
    viewer's gRPC server does; else what it did instead. A silent peer raises TimeoutError."""
    conn.sendall(_HTTP2_PREFACE)
    data = b""
    while len(data) < 9:
        chunk = conn.recv(9 - len(data))
        if not chunk:
            return "it closed the connection"
        data += chunk
    return None if data[3] == 0x04 else "it does not speak HTTP/2"


def check_viewer(url: str, timeout_s: float = VIEWER_CONNECT_TIMEOUT_S) -> None:
    """UserError naming the address unless the viewer accepts a TCP connection and answers the
    HTTP/2 preface of gRPC within timeout_s: rerun's gRPC sink would otherwise retry a refused
    address, or wait on a silent one, for minutes (for ever at the final flush)."""
    host, port = viewer_host_port(url)
    deadline = time.monotonic() + timeout_s
    try:
        while True:     # a refused connection is retried until the deadline: a viewer just starting
            try:
                conn = socket.create_connection((host, port), timeout=max(deadline - time.monotonic(), 0.1))
                break
            except ConnectionRefusedError:
                if time.monotonic() + 0.1 > deadline:
                    raise
                time.sleep(0.1)
        with conn:
            conn.settimeout(max(deadline - time.monotonic(), 0.5))
            if not url.startswith("rerun+https"):
                answer = _http2_settings(conn)
                if answer is not None:
                    raise UserError(f"no rerun viewer at {url}: something listens there but {answer} "
                                    f"(a rerun viewer answers gRPC / HTTP/2)")
    except TimeoutError:
        raise UserError(f"no rerun viewer at {url} (no answer within {timeout_s:g} s): start one "
                        f"with `rerun`, or spawn one / write a file instead") from None
    except OSError as exc:
        raise UserError(f"no rerun viewer at {url} ({exc.strerror or exc}): start one with `rerun`, "
                        f"or spawn one / write a file instead") from None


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


PROBE_BYTES = 1 << 16


def _probe_writable(path: Path) -> None:
    """OutputError unless `path` takes PROBE_BYTES now: rerun's file sink blocks for ever in
    set_sinks when its first write fails (disk full), and a read-only directory is a traceback."""
    try:
        with open(path, "wb") as fh:
            fh.write(bytes(PROBE_BYTES))
            fh.flush()
            os.fsync(fh.fileno())
            fh.truncate(0)
    except OSError as exc:
        with contextlib.suppress(OSError):
            path.unlink()
        shown = path.with_name(final_name(path))    # the name the user gave, not the temporary one
        raise OutputError(f"cannot write {str(shown)!r}: {exc.strerror or exc}") from None


def attach(rec: rr.RecordingStream, *, path: Path | None, url: str | None, blueprint) -> None:
    """Send `rec` to the file and/or the viewer, with `blueprint` as its default layout."""
    sinks = []
    if path is not None:
        _probe_writable(Path(path))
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
