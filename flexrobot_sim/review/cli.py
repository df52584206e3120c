"""`flexrobot review INPUT [-o out.rrd] [--spawn | --connect ADDR]`: look at a run or a study in rerun."""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

from flexrobot_common.errors import UserError
from flexrobot_common.output_file import check_output, refuse_inputs
from flexrobot_common.user_file import checked_regular_file
from flexrobot_fatigue.cutting_plane import parse_angles
from flexrobot_fatigue.haigh import haigh_code
from flexrobot_fatigue.material import get_material
from flexrobot_fatigue.woehler import miner_code


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number > 0")
    return v


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "review", help="visual review in rerun: a run .mcap or a study directory -> .rrd / viewer",
        description="Turn a run (.mcap from `flexrobot simulate -o` or the recorder) or a study directory "
        "(from `flexrobot study -o DIR`) into a rerun recording laid out for reading: the deformed robot in "
        "3D over sim time, joint angles, elastic coordinates, end-effector error, stresses and the fatigue "
        "panel; for a study the Pareto front, configuration matrix, lifetimes and every run. Open the file "
        "with `rerun out.rrd`, or stream straight to a viewer with --spawn / --connect.")
    p.add_argument("input", metavar="INPUT", help="run .mcap file or study directory (holding results.csv)")
    p.add_argument("-o", "--output", metavar="OUT.rrd", default=None,
                   help="recording file to write (default: INPUT with .rrd for a run, DIR/review.rrd for a "
                   "study; not written with --spawn/--connect unless given)")
    view = p.add_mutually_exclusive_group()
    view.add_argument("--spawn", action="store_true", help="start a rerun viewer and stream to it")
    view.add_argument("--connect", metavar="ADDR", default=None,
                      help="stream to a running viewer: PORT, HOST:PORT or rerun+http://HOST:PORT/proxy")
    p.add_argument("--exaggeration", type=_positive, default=None, metavar="X",
                   help="scale of the elastic link deformation in 3D (default: chosen so it is visible)")
    p.add_argument("--frame-rate", type=_positive, default=50.0, metavar="HZ",
                   help="3D frames per second of sim time (default 50)")
    p.add_argument("--no-fatigue", action="store_true", help="leave out the fatigue panel")
    p.add_argument("--haigh", default=None,
                   help="Haigh diagram: fkm or goodman (default: the study's, else fkm)")
    p.add_argument("--miner", default=None,
                   help="Miner variant: original, elementary, haibach (default: the study's, else original)")
    p.add_argument("--angles", default=None, metavar="START:STOP:STEP",
                   help="cutting angles in degrees, stop exclusive (default 0:180:1)")
    p.add_argument("--material", default=None, help="material of every stress point (default: the run's)")
    p.add_argument("--runs", choices=("all", "candidates", "none"), default="all",
                   help="study: which configurations' runs to include as recordings (default all)")
    p.add_argument("--figures", metavar="DIR", default=None,
                   help="also write static report figures (fatigue panel, motion) of the run, or of each "
                   "Pareto candidate of a study, into DIR")
    p.add_argument("--screenshot", metavar="PNG", default=None,
                   help="also render the recording to this PNG with a headless viewer (needs a Vulkan "
                   "driver, e.g. Debian's mesa-vulkan-drivers; needs -o)")
    p.add_argument("--screenshot-time", type=float, default=None, metavar="S",
                   help="sim time of the screenshot (default: the largest end-effector error)")
    p.set_defaults(func=run)


def _checked_outputs(args, src):
    """-o (and --screenshot) once fit to write: no input replaced, directory there, regular file.
    The input must be a study directory or a regular file (never a device or FIFO)."""
    if src.exists() and not src.is_dir():
        checked_regular_file(src, "input", max_bytes=1 << 40)   # runs may be large; devices never
    inputs = [src / "results.csv", src / "trials.csv", src / "study.sqlite"] if src.is_dir() else [src]
    out = args.output
    if out is not None:
        out = check_output(out, "-o", inputs=inputs, suffix=".rrd")
    if args.screenshot is not None:
        refuse_inputs(args.screenshot, "--screenshot", [*inputs, out])
    return out if out is None else Path(out)


def run(args) -> int:
    if args.haigh is not None:
        haigh_code(args.haigh)       # UserError naming the bad value, before any work
    if args.miner is not None:
        miner_code(args.miner)
    if args.material is not None:
        get_material(args.material)
    angles_deg = parse_angles(args.angles) if args.angles else None
    src = Path(args.input)
    out = _checked_outputs(args, src)
    if args.screenshot is not None and out is None and (args.spawn or args.connect):
        raise UserError("--screenshot renders the recording file: give -o FILE.rrd as well")
    # loading rerun and matplotlib and reading the input take seconds: say what is under way at once
    print(f"review: reading {str(src)!r} ...", flush=True)
    # why: review loads matplotlib and rerun; this module must stay light
    from .review import ReviewOptions, describe, is_study_dir, review

    if args.connect is not None:
        # why: sinks loads rerun; this module must stay light
        from .sinks import check_viewer, grpc_url

        check_viewer(grpc_url(args.connect))    # refused or silent: one line now, not a hang later
    options = ReviewOptions(exaggeration=args.exaggeration, frame_rate_hz=args.frame_rate,
                            fatigue=not args.no_fatigue, haigh=args.haigh, miner=args.miner,
                            angles_deg=angles_deg, material=args.material, runs=args.runs,
                            figures_dir=Path(args.figures) if args.figures else None)
    if out is None and not (args.spawn or args.connect):
        out = src / "review.rrd" if is_study_dir(src) else src.with_suffix(".rrd")
    try:
        result = review(src, out, spawn=args.spawn, connect=args.connect, options=options)
    except BaseException:
        if out is not None:       # review writes OUT via .OUT.part: a failed one leaves nothing behind
            with contextlib.suppress(OSError):
                Path(out).with_name(f".{Path(out).name}.part").unlink()
        raise
    where = [str(result.output)] if result.output is not None else []
    if args.spawn or args.connect:
        where.append("the viewer")
    print(f"review: {result.kind} {str(src)!r} -> {' and '.join(where)}")
    text = describe(result)
    if text:
        print(text)
    for f in result.figures:
        print(f"figure: {f}")
    if args.screenshot is not None:
        from .shot import screenshot  # why: shot loads rerun; this module must stay light

        t = args.screenshot_time
        if t is None:
            peaks = [s.t_peak_error_s for s in result.recordings.values()
                     if getattr(s, "t_peak_error_s", None) is not None]
            t = peaks[0] if peaks else None
        png = screenshot(result.output, args.screenshot, time_s=t)
        print(f"screenshot: {png}" + (f" at t = {t:.3f} s" if t is not None else ""))
    return 0
