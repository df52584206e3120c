"""A screenshot of a recording, rendered by a headless rerun viewer (no window, no X server).

Needs a Vulkan driver; on a machine without a GPU, Mesa's software rasterizer (Debian package
mesa-vulkan-drivers, "lavapipe"). The viewer is driven through rerun's ViewerClient: open the
file, wait until it has loaded, put the time cursor at `time_s` (paused), then paint and save;
`rerun --headless FILE --screenshot-to PNG` alone may paint before the data has arrived.
"""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
import time
from pathlib import Path

from rerun.experimental import ViewerClient

from flexrobot_common.environ import environ_restored
from flexrobot_common.errors import UserError

from .sinks import rerun_executable


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def screenshot(rrd, png, *, time_s: float | None = None, timeline: str = "sim_time",
               settle_s: float = 2.0, load_timeout_s: float = 60.0) -> Path:
    """Render `rrd` to `png` (the viewer's default size, 1920 x 1080) and return the PNG path."""
    rrd, png = Path(rrd).resolve(), Path(png).resolve()
    if not rrd.is_file():
        raise UserError(f"recording {str(rrd)!r} does not exist")
    png.parent.mkdir(parents=True, exist_ok=True)
    runtime = None
    with environ_restored(("RUST_LOG", "XDG_RUNTIME_DIR")) as saved:
        os.environ.setdefault("RUST_LOG", "error")     # the viewer inherits our stderr: keep it quiet
        if not saved["XDG_RUNTIME_DIR"]:
            runtime = tempfile.mkdtemp(prefix="rerun-xdg-")
            os.environ["XDG_RUNTIME_DIR"] = runtime
        try:
            viewer = ViewerClient.spawn(headless=True, port=_free_port(), executable_path=rerun_executable(),
                                        hide_welcome_screen=True)
        except Exception as exc:  # noqa: BLE001 - no graphics adapter etc.: say what is needed
            raise UserError(f"cannot start a headless rerun viewer ({exc}); it needs a Vulkan driver, e.g. "
                            f"Debian's mesa-vulkan-drivers") from None
    try:
        viewer.open(str(rrd))
        deadline = time.monotonic() + load_timeout_s
        while True:
            state = viewer.get_state()
            if state.recordings and not state.loading:
                break
            if time.monotonic() > deadline:
                raise UserError(f"the viewer did not finish loading {str(rrd)!r} in {load_timeout_s:g} s")
            time.sleep(0.2)
        if time_s is not None and any(t.name == timeline for r in state.recordings for t in r.timelines):
            viewer.set_time(timeline, duration=float(time_s), play_state="paused")
        # chunks are fetched on demand and plots fit their axes over a few frames
        viewer.save_screenshot(str(png.with_suffix(".warmup.png")))
        time.sleep(settle_s)
        viewer.save_screenshot(str(png))
        png.with_suffix(".warmup.png").unlink(missing_ok=True)
    finally:
        viewer.quit()
        if runtime is not None:
            shutil.rmtree(runtime, ignore_errors=True)
    return png
