"""A design study in rerun: one recording per configuration's run, each with the study overview.

All recordings are application STUDY_APP (one dataset in the viewer), named cNN after the run
file, and selectable in the viewer's recording list; the "study" tab shows the overview with the
selected configuration marked, the "run" tab its run (run_view.py). Without runs (--runs none)
the file holds one recording, "study", with the overview only.

Overview (static):
- ``study/pareto/**``                J_osc [mm] over J_m [%] of every simulated configuration,
  labelled with c; the Pareto candidates (red, joined by the front) and the chosen design (gold)
- ``study/configuration_matrix/**``  the grid of configuration numbers (paper Fig. 3), coloured by
  what became of each configuration
- ``study/lifetime_h/**``            estimated lifetime of every candidate, log scale, infinite marked,
  the required life as a line
- ``study/summary``, ``study/results``  the report (DIR/report.md) and results.csv as text
- ``study/pareto/current``, ``study/configuration_matrix/current``  the recording's configuration
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr

from flexrobot_common.errors import UserError
from flexrobot_sim.optimize.results import read_trials
from flexrobot_sim.study.results import csv_text, read_table
from flexrobot_sim.study.store import read_spec

from .blueprint import STUDY_APP, study_blueprint
from .figures import run_figures
from .options import ReviewOptions, ReviewResult, log_run_with, record_many, run_fatigue_with
from .plot2d import Axes2D, padded_range
from .reader import read_run

COLORS = {"chosen": (242, 183, 1), "pareto": (232, 84, 63), "ok": (170, 170, 170), "skipped": (60, 60, 60),
          "error": (20, 20, 20), "missing": (60, 60, 60)}


@dataclass
class ConfigRow:
    """One row of results.csv (SI; lifetime_h in hours, None when not evaluated)."""

    c: int
    params: dict[str, str]
    status: str
    mass_kg: float | None
    J_m_percent: float | None
    J_osc_m: float | None
    pareto: bool
    lifetime_h: float | None
    chosen: bool
    critical_point: str = ""

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def category(self) -> str:
        if self.chosen:
            return "chosen"
        if self.pareto:
            return "pareto"
        return "error" if self.status.startswith("error") else (self.status or "missing")


@dataclass
class Study:
    path: Path
    keys: list[str]                          # parameter keys, grid order (first varies fastest)
    axis_values: list[list[str]]             # grid values of each key (as written in results.csv)
    rows: list[ConfigRow]
    runs: dict[int, Path]                    # c -> run MCAP
    settings: dict                           # the study's canonical spec (haigh, miner, ...) or {}
    grid: bool = True                        # False: an optimisation directory (trials.csv, no grid)

    @property
    def candidates(self) -> list[ConfigRow]:
        return sorted((r for r in self.rows if r.pareto), key=lambda r: (r.J_m_percent, r.J_osc_m, r.c))

    def grid_index(self, r: ConfigRow) -> tuple[int, ...]:
        return tuple(vals.index(r.params[k]) for k, vals in zip(self.keys, self.axis_values, strict=True))


def _float(text: str, where: str) -> float | None:
    if text is None or text.strip() == "":
        return None
    try:
        return float(text)
    except ValueError:
        raise UserError(f"{where}: {text!r} is not a number") from None


def _number_or_none(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _flag(text: str) -> bool:
    return str(text).strip().lower() in ("1", "true", "yes")


def read_study(path) -> Study:
    """results.csv, the run files and (when present) the study settings of a study directory."""
    path = Path(path)
    csv_path = path / "results.csv"
    grid = csv_path.is_file() or not (path / "trials.csv").is_file()
    if not csv_path.is_file() and grid:
        raise UserError(f"{str(path)!r} is not a study directory (no results.csv)")
    if grid:
        keys, _header, raw = read_table(csv_path)
    else:                    # `flexrobot optimize -o DIR`: trials.csv, trials numbered instead of c
        csv_path = path / "trials.csv"
        keys, raw = read_trials(csv_path)
    rows = []
    for i, d in enumerate(raw, start=2):
        where = f"{csv_path.name} line {i}"
        try:
            c = int(d["c"])
        except ValueError:
            raise UserError(f"{where}: configuration number {d['c']!r} is not an integer") from None
        rows.append(ConfigRow(c=c, params={k: d[k] for k in keys}, status=d["status"],
                              mass_kg=_float(d["mass_kg"], where), J_m_percent=_float(d["J_m_percent"], where),
                              J_osc_m=_float(d["J_osc_m"], where), pareto=_flag(d["pareto"]),
                              lifetime_h=_float(d["lifetime_h"], where), chosen=_flag(d["chosen"]),
                              critical_point=d.get("critical_point") or ""))
    rows.sort(key=lambda r: r.c)
    settings = read_spec(path)
    axis_values = []
    axes = {a[0]: a[1] for a in settings.get("axes", []) if isinstance(a, list) and len(a) == 2}
    for k in keys:
        seen = list(dict.fromkeys(r.params[k] for r in rows))
        if k in axes:   # grid order from the study; values as results.csv writes them (repr)
            order = {csv_text(v): i for i, v in enumerate(axes[k])}
            seen.sort(key=lambda v: order.get(v, len(order)))
        else:   # numbers in numeric order, then the rest (e.g. profile names) as text
            seen.sort(key=lambda v: (_number_or_none(v) is None, _number_or_none(v) or 0.0, v))
        axis_values.append(seen)
    runs = {}
    prefix = "c" if grid else "t"          # runs/cNN.mcap of a study, runs/tNNNN.mcap of an optimisation
    for p in sorted((path / "runs").glob(f"{prefix}*")):
        m = re.fullmatch(prefix + r"(\d+)", p.stem if p.suffix == ".mcap" else p.name)
        if not m:
            continue
        if p.is_dir():       # a study of several load cases: runs/cNN/<case>.mcap, the first by name shown
            p = next(iter(sorted(p.glob("*.mcap"))), None)
        if p is not None:
            runs[int(m.group(1))] = p
    return Study(path, keys, axis_values, rows, runs, settings, grid)



CURRENT_COLOR = (80, 220, 255)


def log_pareto(rec: rr.RecordingStream, st: Study, root: str = "study/pareto", current: int | None = None) -> None:
    ok = [r for r in st.rows if r.ok and r.J_m_percent is not None and r.J_osc_m is not None]
    if not ok:
        rec.log(f"{root}/note", rr.TextDocument("no configuration was simulated successfully"), static=True)
        return
    x = np.array([r.J_m_percent for r in ok])
    y = np.array([r.J_osc_m for r in ok]) * 1e3
    ax = Axes2D(padded_range(x, pad=0.08), padded_range(y, pad=0.08, include_zero=True))
    ax.log(rec, root, x_label="mass change J_m [%]", y_label="J_osc = max |EE error| [mm]")
    cats = [r.category for r in ok]
    rec.log(f"{root}/configurations",
            rr.Points2D(ax.xy(x, y), labels=[str(r.c) for r in ok], show_labels=True,
                        colors=[COLORS[c] for c in cats],
                        radii=rr.Radius.ui_points([6.0 if r.pareto else 3.5 for r in ok])), static=True)
    cands = st.candidates
    if cands:
        cx = [r.J_m_percent for r in cands]
        cy = [r.J_osc_m * 1e3 for r in cands]
        # the front as a staircase: non-dominated points, each step to the next lighter-but-worse one
        sx = np.repeat(cx, 2)[1:]
        sy = np.repeat(cy, 2)[:-1]
        rec.log(f"{root}/front", rr.LineStrips2D([ax.xy(sx, sy)], colors=COLORS["pareto"],
                                                 radii=rr.Radius.ui_points(1.5), draw_order=5.0), static=True)
    here = [r for r in ok if r.c == current]
    if here:
        r = here[0]
        rec.log(f"{root}/current", rr.Points2D(ax.xy([r.J_m_percent], [r.J_osc_m * 1e3]),
                                               radii=rr.Radius.ui_points(15.0), colors=CURRENT_COLOR,
                                               labels=[f"this recording: c={r.c}"], show_labels=False,
                                               draw_order=1.0), static=True)
    chosen = [r for r in ok if r.chosen]
    if chosen:
        r = chosen[0]
        rec.log(f"{root}/chosen", rr.Points2D(ax.xy([r.J_m_percent], [r.J_osc_m * 1e3]),
                                              radii=rr.Radius.ui_points(11.0), colors=COLORS["chosen"],
                                              labels=[f"chosen: c={r.c}"], show_labels=False, draw_order=2.0),
                static=True)


def log_configuration_matrix(rec: rr.RecordingStream, st: Study, root: str = "study/configuration_matrix",
                             current: int | None = None) -> None:
    """Columns: first parameter; rows: the others (flattened, c increasing upwards), as in Fig. 3."""
    sizes = [len(v) for v in st.axis_values]
    ncol = sizes[0] if sizes else 1
    nrow = int(np.prod(sizes[1:])) if len(sizes) > 1 else 1
    ax = Axes2D((-0.5, ncol - 0.5), (-0.5, nrow - 0.5))
    rows = list(np.ndindex(*sizes[1:][::-1])) if len(sizes) > 1 else [()]
    row_labels = [", ".join(st.axis_values[1 + a][k] for a, k in enumerate(idx[::-1])) for idx in rows]
    ax.log(rec, root, x_label=st.keys[0] if st.keys else "", y_label=", ".join(st.keys[1:]),
           x_ticks=np.arange(ncol), y_ticks=np.arange(nrow),
           x_tick_labels=st.axis_values[0] if st.axis_values else [""], y_tick_labels=row_labels)
    rgba = np.zeros((nrow, ncol, 4), np.uint8)
    centres, labels, colors = [], [], []
    for r in st.rows:
        k = st.grid_index(r)
        i = k[0]
        j = int(np.ravel_multi_index(k[1:], sizes[1:], order="F")) if len(k) > 1 else 0
        rgba[nrow - 1 - j, i, :3] = COLORS[r.category]
        rgba[nrow - 1 - j, i, 3] = 255
        centres.append(ax.xy([i], [j])[0])
        labels.append(str(r.c))
        colors.append((0, 0, 0) if r.category in ("ok", "chosen", "pareto") else (230, 230, 230))
    (u0, v0), (u1, v1) = ax.xy([-0.5, ncol - 0.5], [nrow - 0.5, -0.5])
    for r in st.rows:
        if r.c == current:
            k = st.grid_index(r)
            j = int(np.ravel_multi_index(k[1:], sizes[1:], order="F")) if len(k) > 1 else 0
            rec.log(f"{root}/current", rr.Boxes2D(mins=[ax.xy([k[0] - 0.5], [j + 0.5])[0]],
                                                  sizes=[[(u1 - u0) / ncol, (v1 - v0) / nrow]],
                                                  colors=CURRENT_COLOR, radii=rr.Radius.ui_points(3.0),
                                                  draw_order=30.0, labels=[f"c={r.c}"], show_labels=False),
                    static=True)
    rec.log(f"{root}/cells", rr.Image(rgba, color_model="RGBA"), static=True)
    rec.log(f"{root}/cells", rr.Transform3D(translation=[u0, v0, 0.0], scale=[(u1 - u0) / ncol, (v1 - v0) / nrow, 1.0]),
            static=True)
    rec.log(f"{root}/numbers", rr.Points2D(centres, labels=labels, show_labels=True, colors=colors,
                                           radii=0.5, draw_order=20.0), static=True)


def log_lifetimes(rec: rr.RecordingStream, st: Study, root: str = "study/lifetime_h") -> None:
    """Lifetime of each candidate as bars on a log axis [h]; infinite lives reach the top, marked."""
    cands = st.candidates
    required = st.settings.get("required_life_h")
    finite = [r.lifetime_h for r in cands if r.lifetime_h is not None and math.isfinite(r.lifetime_h)
              and r.lifetime_h > 0]
    refs = finite + ([float(required)] if required else [])
    if not cands:
        rec.log(f"{root}/note", rr.TextDocument("no Pareto candidate"), static=True)
        return
    lo = math.floor(math.log10(min(refs))) - 1 if refs else 0
    hi = math.ceil(math.log10(max(refs))) + 1 if refs else 6
    ax = Axes2D((-0.6, len(cands) - 0.4), (lo, hi))
    ax.log(rec, root, x_label="candidate c (lightest first)", y_label="log10 lifetime [h]",
           x_ticks=[], y_ticks=np.arange(lo, hi + 1))
    half = 0.3 * ax.scale()[0]
    for i, r in enumerate(cands):
        h = r.lifetime_h
        if h is None:
            top, label, color = lo, f"c={r.c}: not evaluated", (90, 90, 90)
        elif math.isinf(h):
            top, label, color = hi, f"c={r.c}: infinite", tuple(int(0.55 * v) for v in COLORS[r.category])
        else:
            top, label, color = max(math.log10(h), lo) if h > 0 else lo, f"c={r.c}: {h:.4g} h", COLORS[r.category]
        # strips have round caps of the strip's radius: inset the ends so the bar spans lo..top
        (u, v_lo), (_, v_top) = ax.xy([i, i], [lo, top])
        ends = np.array([[u, v_lo - half], [u, min(v_top + half, v_lo - half)]])
        rec.log(f"{root}/bars/c{r.c}", rr.LineStrips2D([ends], radii=half, colors=color, labels=[label],
                                                       show_labels=False), static=True)
    rec.log(f"{root}/names", rr.Points2D(ax.xy(np.arange(len(cands)), np.full(len(cands), lo))
                                         + (0.0, 0.25 * ax.margin),
                                         labels=[str(r.c) for r in cands], show_labels=True, radii=0.5,
                                         colors=(220, 220, 220)), static=True)
    if required:
        y = math.log10(float(required))
        rec.log(f"{root}/required", rr.LineStrips2D([ax.xy([-0.6, len(cands) - 0.4], [y, y])],
                                                    colors=(255, 255, 255), radii=rr.Radius.ui_points(1.0),
                                                    labels=[f"required {float(required):g} h"], show_labels=True,
                                                    draw_order=10.0), static=True)


def _results_markdown(st: Study) -> str:
    head = ["c", *st.keys, "status", "mass [kg]", "J_m [%]", "J_osc [mm]", "Pareto", "lifetime [h]", "chosen",
            "run"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in st.rows:
        life = "" if r.lifetime_h is None else ("infinite" if math.isinf(r.lifetime_h) else f"{r.lifetime_h:.4g}")
        lines.append("| " + " | ".join([
            str(r.c), *(r.params[k] for k in st.keys), r.status,
            "" if r.mass_kg is None else f"{r.mass_kg:.4f}",
            "" if r.J_m_percent is None else f"{r.J_m_percent:+.2f}",
            "" if r.J_osc_m is None else f"{r.J_osc_m * 1e3:.4g}",
            "yes" if r.pareto else "", life, "**yes**" if r.chosen else "",
            st.runs[r.c].stem if r.c in st.runs else ""]) + " |")
    return "\n".join(lines)


def log_study(rec: rr.RecordingStream, st: Study, current: int | None = None) -> dict:
    """The study overview (the configuration `current` marked); returns counts for the CLI line."""
    log_pareto(rec, st, current=current)
    if st.grid:
        log_configuration_matrix(rec, st, current=current)
    else:                    # continuous parameters have no grid to draw
        rec.log("study/configuration_matrix/note", rr.TextDocument(
            "An optimisation has no configuration grid: c is the trial number; the parallel coordinates of "
            "the Pareto set are in report.md (figures/parallel_coordinates.png)."), static=True)
    log_lifetimes(rec, st)
    report = st.path / "report.md"
    text = report.read_text() if report.is_file() else f"# Study `{st.path.name}`"
    if current is not None:
        text = (f"**This recording: configuration c={current}** (its run is in the *run* tab; the other "
                f"configurations are the other recordings in the list on the left).\n\n---\n\n" + text)
    rec.log("study/summary", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log("study/results", rr.TextDocument(_results_markdown(st), media_type=rr.MediaType.MARKDOWN), static=True)
    return {"configurations": len(st.rows), "candidates": len(st.candidates),
            "chosen": next((f"c={r.c}" for r in st.rows if r.chosen), "none")}


def review_study(src: Path, out: Path | None, url: str | None, options: ReviewOptions) -> ReviewResult:
    """One recording per selected run (overview + run), or the overview alone, to one .rrd and/or a viewer."""
    st = read_study(src)
    wanted = {"all": set(st.runs), "candidates": {r.c for r in st.candidates} & set(st.runs),
              "none": set()}[options.runs]
    s = st.settings
    run_opts = ReviewOptions(**{**options.__dict__})
    run_opts.haigh = options.haigh or s.get("haigh")      # the study's own fatigue settings, unless given
    run_opts.miner = options.miner or s.get("miner")
    if options.angles_deg is None and s.get("angles_deg"):
        a0, a1, da = s["angles_deg"]
        run_opts.angles_deg = np.arange(a0, a1, da, dtype=float)
    result = ReviewResult(out, "study")
    candidates = {r.c for r in st.candidates}
    blueprint = study_blueprint(runs=bool(wanted))

    def item(c: int):
        name = st.runs[c].stem

        def fn(rec):
            log_study(rec, st, current=c)
            run = read_run(st.runs[c])
            analyse = run_opts.fatigue and c in candidates
            opts = ReviewOptions(**{**run_opts.__dict__, "fatigue": analyse})
            if c not in candidates:
                opts.no_fatigue_reason = "not a Pareto candidate: the study estimates the lifetime of candidates only"
            fat = run_fatigue_with(run, opts) if analyse else None
            result.recordings[name] = log_run_with(rec, run, opts, fatigue=fat if fat is not None else analyse)
            if options.figures_dir is not None and c in candidates:
                result.figures += run_figures(run, fat, options.figures_dir, name).values()
        return STUDY_APP, name, blueprint, fn

    if wanted:
        items = [item(c) for c in sorted(wanted)]
    else:
        items = [(STUDY_APP, "study", blueprint,
                  lambda rec: result.recordings.__setitem__("study", log_study(rec, st)))]
    record_many(out, url, items)
    result.study = {"configurations": len(st.rows), "candidates": len(st.candidates),
                    "chosen": next((f"c={r.c}" for r in st.rows if r.chosen), "none"), "runs": len(wanted)}
    return result
