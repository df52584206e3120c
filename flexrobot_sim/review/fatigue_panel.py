"""The fatigue panel of a run: Algorithm 2 per critical point, and what the review draws of it.

Damage per cutting angle (critical plane marked), the rainflow matrix of tau_phi on the critical
plane, the Haigh diagram (sigma_D,a* over sigma_m) with that plane's counted cycles mapped by
Tresca (sigma_m = 2 tau_m, sigma_a = 2 tau_a), and the lifetime t_task / D_max (eq. 5).
All numbers come from flexrobot_fatigue; this module only selects and lays them out.

Entities (static): ``fatigue/summary`` (markdown lifetime table), ``fatigue/damage_per_plane/{all,
critical}`` and ``fatigue/utilisation_per_plane/{all,critical}`` (bar charts over the cutting angle,
deg), ``fatigue/points/<point>/damage_per_plane``, ``fatigue/rainflow/**`` (matrix image over
tau_m x tau_a [MPa], cell counts on hover), ``fatigue/haigh/**`` (endurance curve, cycles).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import matplotlib
import numpy as np
import rerun as rr

from flexrobot_common.topics import split_stress_channels
from flexrobot_fatigue.accumulator import analyse_point
from flexrobot_fatigue.cutting_plane import shear_on_planes, tresca
from flexrobot_fatigue.haigh import endurance_amplitude, fkm_region_boundaries
from flexrobot_fatigue.lifetime import PointLifetime
from flexrobot_fatigue.material import DEFAULT_MATERIAL, Material, get_material
from flexrobot_fatigue.periodic import analyse_period, cycle_windows
from flexrobot_fatigue.rainflow import Cycles, RainflowMatrix, extract_cycles, rainflow_matrix

from .plot2d import Axes2D, padded_range

MPA = 1e-6
CRITICAL_COLOR = (230, 60, 60)
BAR_COLOR = (90, 150, 230)
CURVE_COLOR = (240, 200, 80)


@dataclass
class RunFatigue:
    """Algorithm 2 on every stress point of a run, and the critical point's plane in detail."""

    points: list[PointLifetime]
    materials: dict[str, Material]
    critical: PointLifetime
    tau_phi_pa: np.ndarray           # (n,) shear stress on the critical plane of the critical point
    cycles: Cycles                   # its rainflow cycles (exact)
    matrix: RainflowMatrix           # binned for display
    haigh: str
    miner: str
    notes: list[str] = field(default_factory=list)

    @property
    def material(self) -> Material:
        return self.materials[self.critical.name]


def worst_point(points: list[PointLifetime]) -> PointLifetime:
    """The point with the shortest life; with no damage anywhere, the highest utilisation."""
    def key(p: PointLifetime):
        u = p.utilisation
        return (p.damage, -1.0 if math.isnan(u) else u)
    return max(points, key=key)


def analyse_run(t_s, stress_names, stress_pa, point_materials: dict[str, str], *, haigh="fkm",
                miner="original", angles_deg=None, material: str | None = None,
                n_bins: int = 24, cycle_end_s=None) -> RunFatigue:
    """Algorithm 2 for every point of a stress stream (channels <point>.sigma / <point>.tau).

    With task-cycle ends (cycle_end_s) the panel shows what `flexrobot fatigue` reports by default:
    the last complete task cycle as the periodic steady state (periodic.analyse_period), its
    rainflow the closed period's full cycles; without them the whole history."""
    points, sig_idx, tau_idx = split_stress_channels(stress_names)
    notes = []
    windows = cycle_windows(t_s, cycle_end_s) if cycle_end_s is not None and len(cycle_end_s) else []
    if windows:
        rows, t_cycle_s = windows[-1]
        stress_pa = stress_pa[rows]
        notes.append(f"periodic steady state of the last of {len(windows)} task cycle(s), "
                     f"t_cycle = {t_cycle_s:.4f} s")
    mats: dict[str, Material] = {}
    results = []
    for p, i, j in zip(points, sig_idx, tau_idx, strict=True):
        name = material or point_materials.get(p) or None      # the run may record "" for unknown
        if name is None:
            name = DEFAULT_MATERIAL
            if not notes:
                notes.append(f"the run names no material for its points; {DEFAULT_MATERIAL} assumed")
        mats[p] = get_material(name)
        if windows:
            results.append(analyse_period(stress_pa[:, i], stress_pa[:, j], mats[p], t_cycle_s=t_cycle_s, name=p,
                                          angles_deg=angles_deg, haigh=haigh, miner=miner))
        else:
            results.append(analyse_point(t_s, stress_pa[:, i], stress_pa[:, j], mats[p], name=p,
                                         angles_deg=angles_deg, haigh=haigh, miner=miner))
    crit = worst_point(results)
    k = points.index(crit.name)
    tau_phi = shear_on_planes(stress_pa[:, sig_idx[k]], stress_pa[:, tau_idx[k]], [crit.critical_angle_deg])[0]
    if windows:
        # the period rotated to its maximum and closed by it: every cycle full, as analyse_period counts
        start = int(np.argmax(tau_phi))
        cycles = extract_cycles(np.concatenate([tau_phi[start:], tau_phi[:start + 1]]))
    else:
        cycles = extract_cycles(tau_phi)
    matrix = rainflow_matrix(cycles, n_mean=n_bins, n_amplitude=n_bins)
    return RunFatigue(results, mats, crit, tau_phi, cycles, matrix, haigh, miner, notes)


def _hours(s: float) -> str:
    return "infinite" if math.isinf(s) else f"{s / 3600.0:.4g} h"


def summary_markdown(fat: RunFatigue) -> str:
    """The lifetime table of every point, the critical one first and marked."""
    c = fat.critical
    lines = [
        "# Fatigue (Algorithm 2)",
        "",
        f"**Lifetime: {_hours(c.lifetime_s)}** at critical point `{c.name}`, cutting angle "
        f"{c.critical_angle_deg:g} deg, D_max = {c.damage:.4g} per task of {c.t_task_s:.4g} s "
        f"({fat.material.name}, Haigh {fat.haigh}, Miner {fat.miner}).",
        "",
        "| point | material | D_max per task | critical angle [deg] | cycles | max sigma_a/sigma_D,a* | lifetime |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in sorted(fat.points, key=lambda p: (-p.damage, p.name)):
        mark = " **(critical)**" if p is c else ""
        u = p.utilisation
        lines.append(f"| `{p.name}`{mark} | {fat.materials[p.name].name} | {p.damage:.4g} | "
                     f"{p.critical_angle_deg:g} | {p.cycles:g} | {'-' if math.isnan(u) else f'{u:.3f}'} | "
                     f"{_hours(p.lifetime_s)} |")
    lines += ["", *[f"*Note: {n}.*" for n in fat.notes]]
    return "\n".join(lines)


def log_fatigue(rec: rr.RecordingStream, fat: RunFatigue, root: str = "fatigue") -> None:
    """Log the fatigue panel (all static: it summarises the whole task)."""
    c = fat.critical
    rec.log(f"{root}/summary", rr.TextDocument(summary_markdown(fat), media_type=rr.MediaType.MARKDOWN),
            static=True)
    step = float(np.median(np.diff(c.angles_deg))) if c.angles_deg.size > 1 else 1.0
    rec.log(f"{root}/damage_per_plane/all",
            rr.BarChart(c.damage_per_plane, abscissa=c.angles_deg, widths=np.full(c.angles_deg.size, 0.9 * step),
                        color=BAR_COLOR), static=True)
    rec.log(f"{root}/damage_per_plane/critical",
            rr.BarChart([c.damage], abscissa=[c.critical_angle_deg], widths=[1.5 * step], color=CRITICAL_COLOR),
            static=True)
    if c.utilisation_per_plane is not None:
        rec.log(f"{root}/utilisation_per_plane/all",
                rr.BarChart(c.utilisation_per_plane, abscissa=c.angles_deg,
                            widths=np.full(c.angles_deg.size, 0.9 * step), color=BAR_COLOR), static=True)
        rec.log(f"{root}/utilisation_per_plane/critical",
                rr.BarChart([c.utilisation_per_plane[c.critical_index]], abscissa=[c.critical_angle_deg],
                            widths=[1.5 * step], color=CRITICAL_COLOR), static=True)
    for p in fat.points:  # every point's damage per plane, for comparison in the entity tree
        rec.log(f"{root}/points/{rr.escape_entity_path_part(p.name)}/damage_per_plane",
                rr.BarChart(p.damage_per_plane, abscissa=p.angles_deg), static=True)
    log_rainflow(rec, fat.matrix, f"{root}/rainflow",
                 title=f"rainflow matrix of tau_phi, {c.name} at {c.critical_angle_deg:g} deg")
    log_haigh(rec, fat, f"{root}/haigh")


def log_rainflow(rec: rr.RecordingStream, m: RainflowMatrix, path: str, *, title: str = "") -> None:
    """The binned rainflow matrix as coloured cells (log count) on tau_m x tau_a axes [MPa]."""
    me, ae = m.mean_edges * MPA, m.amplitude_edges * MPA
    ax = Axes2D((float(me[0]), float(me[-1])), (float(ae[0]), float(ae[-1])))
    ax.log(rec, path, x_label="tau_m [MPa]", y_label="tau_a [MPa]", title=title)
    counts = m.counts                                      # (n_mean, n_amp)
    # Image rows run downwards: put the largest amplitude on top.
    level = np.log1p(counts.T[::-1]) / max(np.log1p(counts.max()), 1e-12)
    rgba = (matplotlib.colormaps["viridis"](level) * 255).astype(np.uint8)
    rgba[..., 3] = np.where(counts.T[::-1] > 0, 255, 0)    # empty cells stay transparent
    (u0, v0), (u1, v1) = ax.xy([me[0], me[-1]], [ae[-1], ae[0]])
    rec.log(f"{path}/matrix", rr.Image(rgba, color_model="RGBA"), static=True)
    rec.log(f"{path}/matrix", rr.Transform3D(translation=[u0, v0, 0.0],
                                             scale=[(u1 - u0) / counts.shape[0], (v1 - v0) / counts.shape[1], 1.0]),
            static=True)
    i, j = np.nonzero(counts)
    centres = ax.xy(0.5 * (me[i] + me[i + 1]), 0.5 * (ae[j] + ae[j + 1]))
    rec.log(f"{path}/cells", rr.Points2D(centres, radii=0.5, colors=(255, 255, 255),
                                         labels=[f"n = {counts[a, b]:g}" for a, b in zip(i, j, strict=True)],
                                         show_labels=False), static=True)


def log_haigh(rec: rr.RecordingStream, fat: RunFatigue, path: str, n_curve: int = 400) -> None:
    """Haigh diagram sigma_D,a*(sigma_m) [MPa] with the critical plane's cycles (Tresca) over it."""
    mat = fat.material
    sm, sa = tresca(fat.cycles.mean, fat.cycles.amplitude)
    lo_b, _mid, hi_b = fkm_region_boundaries(mat.sigma_W_pa, mat.M_sigma)
    x_lo, x_hi = padded_range(np.concatenate([sm, [1.3 * lo_b, 1.3 * hi_b]]))
    grid = np.linspace(x_lo, x_hi, n_curve)
    curve = np.asarray(endurance_amplitude(grid, mat, fat.haigh))
    y_hi = padded_range(np.concatenate([sa, curve]), include_zero=True)[1]
    ax = Axes2D((x_lo * MPA, x_hi * MPA), (0.0, y_hi * MPA))
    ax.log(rec, path, x_label="sigma_m [MPa]", y_label="sigma_a [MPa]",
           title=f"Haigh ({fat.haigh}, {mat.name}): cycles of {fat.critical.name}")
    rec.log(f"{path}/endurance", rr.LineStrips2D([ax.xy(grid * MPA, curve * MPA)], colors=CURVE_COLOR,
                                                 radii=1.5, labels=["sigma_D,a*"]), static=True)
    damaging = sa > np.asarray(endurance_amplitude(sm, mat, fat.haigh))
    colors = np.where(damaging[:, None], CRITICAL_COLOR, (120, 200, 255)).astype(np.uint8)
    rec.log(f"{path}/cycles", rr.Points2D(ax.xy(sm * MPA, sa * MPA), colors=colors,
                                          radii=rr.Radius.ui_points(np.where(fat.cycles.count >= 1.0, 4.0, 2.5)),
                                          labels=[f"sigma_m = {a * MPA:.4g} MPa, sigma_a = {b * MPA:.4g} MPa, "
                                                  f"n = {n:g}" for a, b, n in zip(sm, sa, fat.cycles.count,
                                                                                    strict=True)],
                                          show_labels=False), static=True)
