"""`flexrobot review` without the argument parsing: a run MCAP or a study directory -> recordings."""

from __future__ import annotations

import math
from pathlib import Path

from flexrobot_common.errors import UserError

from . import sinks
from .blueprint import RUN_APP, run_blueprint
from .figures import run_figures
from .options import ReviewOptions, ReviewResult, log_run_with, run_fatigue_with
from .reader import read_run
from .run_view import RunSummary
from .study_view import review_study


def is_study_dir(path: Path) -> bool:
    # a study (results.csv) or an optimisation (trials.csv, `flexrobot optimize`)
    return path.is_dir() and ((path / "results.csv").is_file() or (path / "trials.csv").is_file())


def review(input_path, output=None, *, spawn: bool = False, connect: str | None = None,
           options: ReviewOptions | None = None) -> ReviewResult:
    """Record a run (.mcap) or a study (DIR with results.csv) to `output` and/or a viewer."""
    options = options or ReviewOptions()
    src = Path(input_path)
    if not src.exists():
        raise UserError(f"review input {str(src)!r} does not exist")
    url = sinks.spawn_viewer() if spawn else (sinks.grpc_url(connect) if connect is not None else None)
    out = Path(output) if output is not None else None
    if out is not None:
        if out.suffix != ".rrd":
            raise UserError(f"-o {str(out)!r}: the recording file must end in .rrd")
        if not out.parent.exists():
            raise UserError(f"-o {str(out)!r}: directory {str(out.parent)!r} does not exist")
    if out is None and url is None:
        raise UserError("give -o FILE.rrd, --spawn or --connect ADDR")
    if options.figures_dir is not None:
        fdir = Path(options.figures_dir)
        if fdir.exists() and not fdir.is_dir():
            raise UserError(f"--figures {str(fdir)!r} is a file, not a directory")
    if is_study_dir(src):
        return review_study(src, out, url, options)
    if src.is_dir():
        raise UserError(f"{str(src)!r} is a directory without results.csv: not a study directory")
    return review_run(src, out, url, options)


def review_run(src: Path, out: Path | None, url: str | None, options: ReviewOptions) -> ReviewResult:
    run = read_run(src)
    fat = run_fatigue_with(run, options) if options.fatigue else None
    # with no damage anywhere, the utilisation per plane is what tells the planes apart
    tab = "utilisation" if fat is not None and fat.critical.damage == 0.0 else "damage"
    tmp = out.with_name(f".{out.name}.part") if out is not None else None
    rec = sinks.new_recording(RUN_APP, src.stem)
    sinks.attach(rec, path=tmp, url=url, blueprint=run_blueprint(fatigue_tab=tab))
    try:
        summary = log_run_with(rec, run, options, fatigue=fat if fat is not None else options.fatigue)
    finally:
        sinks.finish(rec)
    if tmp is not None:
        tmp.replace(out)
    result = ReviewResult(out, "run", {src.stem: summary})
    if options.figures_dir is not None:
        result.figures += run_figures(run, fat, options.figures_dir, src.stem).values()
    return result


def describe(result: ReviewResult) -> str:
    """One human line per recording (for the CLI)."""
    lines = []
    if result.study is not None:
        lines.append("  study: " + ", ".join(f"{k} {v}" for k, v in result.study.items()))
    for name, s in result.recordings.items():
        if isinstance(s, RunSummary):
            parts = [f"{s.n_samples} samples", f"{s.n_frames} 3D frames"]
            if math.isfinite(s.exaggeration):
                parts.append(f"deformation x{s.exaggeration:g}")
            if s.lifetime_s is not None:
                life = "infinite" if math.isinf(s.lifetime_s) else f"{s.lifetime_s / 3600:.4g} h"
                parts.append(f"lifetime {life} at {s.critical_point}")
            lines.append(f"  {name}: " + ", ".join(parts))
            lines += [f"    note: {n}" for n in s.notes]
        elif result.study is None:
            lines.append(f"  {name}: " + ", ".join(f"{k} {v}" for k, v in s.items()))
    return "\n".join(lines)

