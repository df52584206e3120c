"""A run in rerun: the deformed robot in 3D over sim time, time series, and the fatigue panel.

Entity tree (timeline ``sim_time``, a duration in s of simulation time):

- ``robot/**``             3D (see shape3d.py): deformed links, joints, end-effector paths
- ``series/joints/<joint>``      desired, motor and link angle [deg]
- ``series/torque_nm/<joint>``   motor and gear torque [N m]
- ``series/elastic_bending/<link>``, ``series/elastic_torsion/<link>``   Ritz coordinates q_e
- ``series/ee_error_mm``   end-effector position error x, y, z, |.| [mm]
- ``series/ee_error_mm/residual_windows``  the dwells J_residual and t_settle look at: a pulse as
                           high as the largest |error| inside them, 0 outside (criteria.py)
- ``series/sigma_mpa/<point>``, ``series/tau_mpa/<point>``   stresses at the critical points [MPa]
- ``events/task_cycle``    a text event at the end of each task cycle
- ``fatigue/**``           static fatigue panel (fatigue_panel.py)
- ``overview``             static markdown: file, mass, J_osc, t_task, lifetime, exaggeration, notes
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np
import rerun as rr

from flexrobot_common import topics

from ..criteria import CRITERIA
from .blueprint import TIMELINE
from .fatigue_panel import RunFatigue, analyse_run, log_fatigue
from .reader import RunData, Stream
from .shape3d import log_robot

MM, MPA = 1e3, 1e-6
SERIES_COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                 (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


@dataclass
class RunSummary:
    """What log_run put into the recording (entity paths and row counts), for CLI output and tests."""

    n_samples: int = 0
    n_frames: int = 0
    exaggeration: float = math.nan
    entities: dict[str, int] = field(default_factory=dict)      # entity path -> rows on sim_time
    lifetime_s: float | None = None
    t_peak_error_s: float | None = None      # sim time of the largest end-effector error
    critical_point: str | None = None
    notes: list[str] = field(default_factory=list)


def ep(*parts: str) -> str:
    """Entity path from parts, each escaped (channel names carry dots and may carry slashes)."""
    return "/".join(rr.escape_entity_path_part(p) for p in parts)


def send_series(rec: rr.RecordingStream, path: str, t_s: np.ndarray, values: np.ndarray, names: list[str],
                summary: RunSummary, colors=None) -> None:
    """One entity of len(names) scalar series over sim_time (columnar: one chunk, no Python loop)."""
    values = np.asarray(values, dtype=float).reshape(len(t_s), len(names))
    colors = colors or [SERIES_COLORS[i % len(SERIES_COLORS)] for i in range(len(names))]
    rec.log(path, rr.SeriesLines(names=names, colors=colors), static=True)
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t_s)],
                     columns=rr.Scalars.columns(scalars=values))
    summary.entities[path] = len(t_s)


def _angles(rec, run: RunData, summary: RunSummary) -> None:
    link, motor, desired = (run.stream(t) for t in (topics.LINK_JOINTS, topics.MOTOR_JOINTS,
                                                     topics.DESIRED_JOINTS))
    base = link or motor or desired
    if base is None:
        return
    for name in base.names:
        cols, names, t = [], [], None
        for label, s in (("desired", desired), ("motor", motor), ("link", link)):
            if s is None or name not in s.names or s.positions.shape[1] == 0:
                continue
            if t is not None and (s.t_s.shape != t.shape or not np.array_equal(s.t_s, t)):
                # Streams on different clocks cannot share a row; log them separately.
                send_series(rec, ep("series", "joints", name, label), s.t_s,
                            np.degrees(s.channel(name)), [f"{name} {label}"], summary)
                continue
            t = s.t_s
            cols.append(np.degrees(s.channel(name)))
            names.append(f"{name} {label}")
        if cols:
            send_series(rec, ep("series", "joints", name), t, np.column_stack(cols), names, summary)
        torques = [(lab, s) for lab, s in (("motor", motor), ("gear", link))
                   if s is not None and name in s.names and s.effort.shape[1] == len(s.names)]
        if torques and all(np.array_equal(s.t_s, torques[0][1].t_s) for _, s in torques):
            send_series(rec, ep("series", "torque_nm", name), torques[0][1].t_s,
                        np.column_stack([s.channel(name, "effort") for _, s in torques]),
                        [f"{name} {lab}" for lab, _ in torques], summary)


def _elastic(rec, s: Stream, summary: RunSummary) -> None:
    groups: dict[tuple[str, str], list[int]] = {}
    for i, name in enumerate(s.names):
        link, _, coord = name.rpartition(".")
        kind = "torsion" if coord.startswith("theta") else "bending"
        groups.setdefault((link or "link", kind), []).append(i)
    for (link, kind), idx in groups.items():
        send_series(rec, ep("series", f"elastic_{kind}", link), s.t_s, s.positions[:, idx],
                    [f"{link}.{s.names[i].rpartition('.')[2]}" for i in idx], summary)


def run_criteria(run: RunData) -> dict:
    """The run's criteria record (META_RUN "criteria", criteria.Criteria.to_dict()), {} if absent."""
    try:
        crit = json.loads(run.meta_run.get("criteria", "{}"))
    except (TypeError, ValueError):
        return {}
    return crit if isinstance(crit, dict) else {}


def _end_effector(rec, s: Stream, summary: RunSummary, windows=()) -> None:
    wanted = [c for c in ("error.x", "error.y", "error.z", "error.norm") if c in s.names]
    if "error.norm" in s.names and s.t_s.size:
        summary.t_peak_error_s = float(s.t_s[int(np.argmax(s.channel("error.norm")))])
    if wanted:
        send_series(rec, "series/ee_error_mm", s.t_s, np.column_stack([s.channel(c) * MM for c in wanted]),
                    [c.split(".")[1] for c in wanted], summary)
    if windows and "error.norm" in s.names and s.t_s.size:
        # the residual-vibration windows as a pulse on the same plot, as high as the error inside them
        inside = np.zeros(s.t_s.size, dtype=bool)
        for lo, hi in windows:
            inside |= (s.t_s >= lo - 1e-9) & (s.t_s <= hi + 1e-9)
        top = float(s.channel("error.norm")[inside].max(initial=0.0)) * MM
        send_series(rec, "series/ee_error_mm/residual_windows", s.t_s, np.where(inside, top, 0.0),
                    ["residual-vibration window (dwell after a move)"], summary, [(120, 120, 120)])


def _stress(rec, s: Stream, summary: RunSummary) -> None:
    points, sig, tau = topics.split_stress_channels(s.names)
    for k, p in enumerate(points):
        color = [SERIES_COLORS[k % len(SERIES_COLORS)]]
        send_series(rec, ep("series", "sigma_mpa", p), s.t_s, s.positions[:, sig[k]] * MPA, [p], summary, color)
        send_series(rec, ep("series", "tau_mpa", p), s.t_s, s.positions[:, tau[k]] * MPA, [p], summary, color)


def log_time_series(rec: rr.RecordingStream, run: RunData, summary: RunSummary) -> None:
    """Every time series panel of a run."""
    _angles(rec, run, summary)
    if (s := run.stream(topics.ELASTIC)) is not None:
        _elastic(rec, s, summary)
    if (s := run.stream(topics.END_EFFECTOR)) is not None:
        _end_effector(rec, s, summary, run_criteria(run).get("dwell_windows_s") or ())
    if (s := run.stream(topics.STRESS)) is not None:
        _stress(rec, s, summary)
    if run.cycle_end_s.size:
        rec.send_columns("events/task_cycle", indexes=[rr.TimeColumn(TIMELINE, duration=run.cycle_end_s)],
                         columns=rr.TextLog.columns(text=[f"end of task cycle {i + 1}"
                                                          for i in range(run.cycle_end_s.size)]))
        summary.entities["events/task_cycle"] = int(run.cycle_end_s.size)
    summary.n_samples = max((st.t_s.size for st in run.streams.values()), default=0)


def run_fatigue(run: RunData, *, haigh: str = "fkm", miner: str = "original", angles_deg=None,
                material: str | None = None):
    """Algorithm 2 on every stress point of the run (fatigue_panel.RunFatigue), None without stresses."""
    stress = run.stream(topics.STRESS)
    if stress is None or stress.t_s.size < 2:
        return None

    return analyse_run(stress.t_s, stress.names, stress.positions, run.meta_points, haigh=haigh,
                       miner=miner, angles_deg=angles_deg, material=material, cycle_end_s=run.cycle_end_s)


def log_run(rec: rr.RecordingStream, run: RunData, *, exaggeration: float | None = None,
            frame_rate_hz: float = 50.0, fatigue=True, haigh: str = "fkm", miner: str = "original",
            angles_deg=None, material: str | None = None, no_fatigue_reason: str = "not requested") -> RunSummary:
    """Log a whole run into `rec`: 3D robot, time series and the fatigue panel.

    fatigue: True (analyse here), False (no panel, `no_fatigue_reason` says why) or a RunFatigue
    computed beforehand with run_fatigue (e.g. to choose the blueprint)."""
    summary = RunSummary()
    log_time_series(rec, run, summary)
    log_robot(rec, run, summary, exaggeration=exaggeration, frame_rate_hz=frame_rate_hz)
    fat = fatigue if isinstance(fatigue, RunFatigue) else (
        run_fatigue(run, haigh=haigh, miner=miner, angles_deg=angles_deg, material=material) if fatigue else None)
    if fat is not None:
        log_fatigue(rec, fat)
        summary.lifetime_s = fat.critical.lifetime_s
        summary.critical_point = fat.critical.name
        summary.notes += fat.notes
    else:
        reason = "the run has no stress stream" if fatigue else no_fatigue_reason
        summary.notes.append(f"no fatigue panel: {reason}")
        rec.log("fatigue/summary", rr.TextDocument(f"No fatigue panel for this run: {reason}."), static=True)
    log_overview(rec, run, summary)
    return summary


def log_overview(rec: rr.RecordingStream, run: RunData, summary: RunSummary) -> None:
    """A short markdown description of the run (file, task, criteria, exaggeration)."""
    m = run.meta_run
    lines = [f"# Run `{run.path.name}`", ""]
    if "mass_kg" in m:
        lines.append(f"- moved mass m(p): {float(m['mass_kg']):.4g} kg")
    if "J_osc_m" in m:
        lines.append(f"- J_osc = max |EE error|: {float(m['J_osc_m']) * MM:.4g} mm")
    crit = run_criteria(run)
    for name, c in CRITERIA.items():
        if isinstance(crit.get(name), int | float):
            extra = ""
            if name == "t_settle":
                extra = f" (band {crit.get('settle_tol_m', 0.0) * MM:g} mm" + (
                    ", not settled within a dwell: a lower bound)" if crit.get("t_settle_bound") else ")")
            lines.append(f"- {name}: {crit[name] * c.display_factor:.4g} {c.display_unit}{extra}")
    if crit.get("dwell_windows_s"):
        lines.append(f"- residual-vibration windows (dwells after a move, grey on the error plot): "
                     f"{len(crit['dwell_windows_s'])}")
    lines.append(f"- task duration t_task: {run.t_task_s:.4g} s, {run.cycle_end_s.size} task cycle(s), "
                 f"{summary.n_samples} samples")
    if summary.lifetime_s is not None:
        life = "infinite" if math.isinf(summary.lifetime_s) else f"{summary.lifetime_s / 3600:.4g} h"
        lines.append(f"- estimated lifetime: {life} (critical point `{summary.critical_point}`)")
    if math.isfinite(summary.exaggeration):
        lines.append(f"- 3D deformation shown x{summary.exaggeration:g}")
    if run.truncated:
        lines.append("- the file was cut short; shown up to its last complete record")
    lines += [f"- note: {n}" for n in summary.notes]
    rec.log("overview", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)
