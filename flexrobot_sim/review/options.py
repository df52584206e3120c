"""What a review shows and how (the CLI options), what it produced, and the run logging and
recording helpers that the run review (review.py) and the study review (study_view.py) share."""

from __future__ import annotations

import shutil
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from . import sinks
from .run_view import RunSummary, log_run, run_fatigue


@dataclass
class ReviewOptions:
    """What to show and how (the CLI options)."""

    exaggeration: float | None = None       # None: chosen so the deformation is visible
    frame_rate_hz: float = 50.0             # 3D frames per second of sim time
    fatigue: bool = True
    haigh: str | None = None                # None: the study's setting, else "fkm"
    miner: str | None = None                # None: the study's setting, else "original"
    angles_deg: object = None               # None: 0..179 deg in 1 deg steps
    material: str | None = None             # override the run's point materials
    runs: str = "all"                       # study: which runs to include (all | candidates | none)
    no_fatigue_reason: str = "not requested"
    figures_dir: Path | None = None         # also write static figures (figures.py) here


@dataclass
class ReviewResult:
    output: Path | None
    kind: str                               # "run" or "study"
    recordings: dict[str, RunSummary | dict] = field(default_factory=dict)   # name -> summary
    study: dict | None = None               # study: counts (configurations, candidates, chosen, runs)
    figures: list[Path] = field(default_factory=list)


def run_fatigue_with(run, options: ReviewOptions):
    """run_fatigue with the options' settings (None without stresses)."""
    return run_fatigue(run, haigh=options.haigh or "fkm", miner=options.miner or "original",
                       angles_deg=options.angles_deg, material=options.material)


def log_run_with(rec, run, options: ReviewOptions, fatigue=None) -> RunSummary:
    return log_run(rec, run, exaggeration=options.exaggeration, frame_rate_hz=options.frame_rate_hz,
                   fatigue=options.fatigue if fatigue is None else fatigue, haigh=options.haigh or "fkm",
                   miner=options.miner or "original",
                   angles_deg=options.angles_deg, material=options.material,
                   no_fatigue_reason=options.no_fatigue_reason)


def record_many(out: Path | None, url: str | None, items) -> None:
    """Log several recordings (items: (app_id, name, blueprint, fn(rec))) to one .rrd and/or a viewer.

    Recording ids share a random prefix and then sort in item order (the viewer lists them so)."""
    workdir = Path(tempfile.mkdtemp(prefix=".review-", dir=out.parent)) if out is not None else None
    token = uuid.uuid4().hex[:12]
    try:
        parts = []
        for i, (app, name, blueprint, fn) in enumerate(items):
            part = workdir / f"{i:04d}.rrd" if workdir is not None else None
            rec = sinks.new_recording(app, name, recording_id=f"{token}-{i:04d}-{name}")
            sinks.attach(rec, path=part, url=url, blueprint=blueprint)
            try:
                fn(rec)
            finally:
                sinks.finish(rec)
            if part is not None:
                parts.append(part)
        if out is not None:
            sinks.merge_rrd(parts, out)
    finally:
        if workdir is not None:
            shutil.rmtree(workdir, ignore_errors=True)
