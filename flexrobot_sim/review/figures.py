"""Static figures of a run for reports (matplotlib Agg, no pyplot state).

- ``<name>_fatigue.png``: damage per cutting angle with the critical plane marked, the rainflow
  matrix of tau_phi on that plane, the Haigh diagram with its cycles (Tresca), and the lifetime
  of every point (paper section 4, Algorithm 2);
- ``<name>_motion.png``: end-effector error and the stresses at the critical point over sim time.

The study's own figures (configuration matrix, Pareto front, lifetimes) are flexrobot_sim.study.figures.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from flexrobot_common import topics
from flexrobot_fatigue.cutting_plane import tresca
from flexrobot_fatigue.haigh import endurance_amplitude, fkm_region_boundaries

from .fatigue_panel import RunFatigue
from .reader import RunData

DPI = 130
MPA = 1e-6


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    return path


def _life(s: float) -> str:
    return "infinite" if math.isinf(s) else f"{s / 3600.0:.4g} h"


def fatigue_figure(fat: RunFatigue, path: Path, title: str = "") -> Path:
    """The fatigue panel as one 2 x 2 figure."""
    c, mat = fat.critical, fat.material
    fig = Figure(figsize=(11.0, 8.0))
    (a1, a2), (a3, a4) = fig.subplots(2, 2)
    per_plane = c.damage_per_plane if c.damage > 0 or c.utilisation_per_plane is None else c.utilisation_per_plane
    label = "damage D(phi) per task" if per_plane is c.damage_per_plane else "max sigma_a / sigma_D,a* (no damage)"
    step = float(np.median(np.diff(c.angles_deg))) if c.angles_deg.size > 1 else 1.0
    a1.bar(c.angles_deg, per_plane, width=0.9 * step, color="#5a96e6")
    a1.bar([c.critical_angle_deg], [per_plane[c.critical_index]], width=1.5 * step, color="#e63c3c",
           label=f"critical: {c.critical_angle_deg:g} deg")
    a1.set_xlabel("cutting angle phi [deg]")
    a1.set_ylabel(label)
    a1.set_title(f"{c.name}: per cutting plane", fontsize=10)
    a1.legend(fontsize=8)
    m = fat.matrix
    counts = np.where(m.counts > 0, m.counts, np.nan)
    if np.isfinite(counts).any():
        mesh = a2.pcolormesh(m.mean_edges * MPA, m.amplitude_edges * MPA, counts.T,
                             norm=LogNorm(vmin=np.nanmin(counts), vmax=max(np.nanmax(counts), np.nanmin(counts) * 1.01)),
                             cmap="viridis")
        fig.colorbar(mesh, ax=a2, label="cycles")
    a2.set_xlabel("tau_m [MPa]")
    a2.set_ylabel("tau_a [MPa]")
    a2.set_title(f"rainflow matrix of tau_phi at {c.critical_angle_deg:g} deg", fontsize=10)
    sm, sa = tresca(fat.cycles.mean, fat.cycles.amplitude)
    lo, _mid, hi = fkm_region_boundaries(mat.sigma_W_pa, mat.M_sigma)
    x = np.linspace(min(1.3 * lo, sm.min(initial=0.0)), max(1.3 * hi, sm.max(initial=0.0)), 400)
    a3.plot(x * MPA, np.asarray(endurance_amplitude(x, mat, fat.haigh)) * MPA, color="#f0c850",
            label=f"sigma_D,a* ({fat.haigh}, {mat.name})")
    damaging = sa > np.asarray(endurance_amplitude(sm, mat, fat.haigh))
    a3.scatter(sm[~damaging] * MPA, sa[~damaging] * MPA, s=10, color="#78c8ff", label="cycles")
    if damaging.any():
        a3.scatter(sm[damaging] * MPA, sa[damaging] * MPA, s=14, color="#e63c3c", label="damaging cycles")
    a3.set_xlabel("sigma_m [MPa]")
    a3.set_ylabel("sigma_a [MPa]")
    a3.set_ylim(bottom=0.0)
    a3.set_title("Haigh diagram, cycles of the critical plane (Tresca)", fontsize=10)
    a3.legend(fontsize=8)
    a4.axis("off")
    rows = sorted(fat.points, key=lambda p: (-p.damage, p.name))
    a4.table(cellText=[[p.name, fat.materials[p.name].name, f"{p.damage:.3g}", f"{p.critical_angle_deg:g}",
                        _life(p.lifetime_s)] for p in rows],
             colLabels=["point", "material", "D per task", "phi [deg]", "lifetime"], loc="upper center",
             cellLoc="left", fontsize=8)
    a4.set_title(f"lifetime {_life(c.lifetime_s)} at {c.name} (t_task = {c.t_task_s:.4g} s, Miner {fat.miner})",
                 fontsize=10)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def motion_figure(run: RunData, path: Path, critical_point: str | None = None, title: str = "") -> Path:
    """End-effector error and the critical point's stresses over sim time."""
    fig = Figure(figsize=(11.0, 6.0))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    ee = run.stream(topics.END_EFFECTOR)
    if ee is not None:
        for ch in ("error.x", "error.y", "error.z", "error.norm"):
            if ch in ee.names:
                a1.plot(ee.t_s, ee.channel(ch) * 1e3, label=ch.split(".")[1], linewidth=1.4 if ch.endswith("norm") else 0.9)
        a1.legend(fontsize=8, ncols=4)
    a1.set_ylabel("end-effector error [mm]")
    st = run.stream(topics.STRESS)
    if st is not None:
        points, si, ti = topics.split_stress_channels(st.names)
        k = points.index(critical_point) if critical_point in points else 0
        a2.plot(st.t_s, st.positions[:, si[k]] * MPA, label=f"sigma {points[k]}")
        a2.plot(st.t_s, st.positions[:, ti[k]] * MPA, label=f"tau {points[k]}")
        a2.legend(fontsize=8)
    a2.set_ylabel("stress [MPa]")
    a2.set_xlabel("sim time [s]")
    for t in run.cycle_end_s:
        for a in (a1, a2):
            a.axvline(t, color="#999999", linewidth=0.6, linestyle="--")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def run_figures(run: RunData, fat: RunFatigue | None, out_dir, name: str) -> dict[str, Path]:
    """Write the run's figures into out_dir; returns {kind: path}."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    done = {"motion": motion_figure(run, out_dir / f"{name}_motion.png",
                                    fat.critical.name if fat is not None else None, title=name)}
    if fat is not None:
        done["fatigue"] = fatigue_figure(fat, out_dir / f"{name}_fatigue.png", title=name)
    return done
