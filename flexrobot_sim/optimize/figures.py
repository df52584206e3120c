"""Optimisation figures (matplotlib Agg, no pyplot state): the Pareto front of (J_m, J_osc) with
a grid study's front overlaid (--compare), the hypervolume against the number of trials, and the
parallel coordinates of the Pareto set."""

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from flexrobot_sim.optimize import hypervolume as hv
from flexrobot_sim.optimize.results import OptimizeResult, objective_matrix
from flexrobot_sim.study.pareto import pareto_mask

FIGURES = {"pareto": "pareto_front.png", "hypervolume": "hypervolume.png", "parallel": "parallel_coordinates.png"}
_DPI = 130


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=_DPI, metadata={"Software": None}, bbox_inches="tight")
    return path


def _front_line(F: np.ndarray) -> np.ndarray:
    front = F[pareto_mask(F)]
    return front[np.argsort(front[:, 0], kind="stable")]


def pareto_front(result: OptimizeResult, path: Path, grid_F: np.ndarray | None = None) -> Path:
    """J_osc [mm] over J_m [%]: every simulated trial (infeasible ones crossed), the Pareto set,
    the chosen design; the grid's configurations and front when given."""
    fig = Figure(figsize=(6.4, 4.6))
    ax = fig.add_subplot()
    if grid_F is not None and len(grid_F):
        ax.scatter(grid_F[:, 0], grid_F[:, 1] * 1e3, s=8, color="#9bb7d4", label="grid configurations")
        g = _front_line(grid_F)
        ax.step(g[:, 0], g[:, 1] * 1e3, where="post", color="#2b5d8c", linewidth=1.4, label="grid front")
    ok = [r for r in result.rows if r.ok]
    for feasible, style in ((True, dict(marker="o", color="#b0b0b0", label="trial")),
                            (False, dict(marker="x", color="#7a7a7a", label="trial below the required life"))):
        pts = [(r.J_m_percent, r.J_osc_m * 1e3) for r in ok if r.feasible == feasible]
        if pts:
            ax.scatter(*np.array(pts).T, s=12, **style)
    cand = result.candidates
    if cand:
        P = np.array([(r.J_m_percent, r.J_osc_m * 1e3) for r in cand])
        ax.plot(P[:, 0], P[:, 1], "o-" if len(result.spec.objectives) == 2 else "o", color="#e8543f",
                markersize=4, label="Pareto set")
    if result.chosen is not None:
        ax.scatter([result.chosen.J_m_percent], [result.chosen.J_osc_m * 1e3], s=90, marker="*", color="#f2b701",
                   edgecolor="black", zorder=5, label=f"chosen (trial {result.chosen.c})")
    ax.set_xlabel("J_m [%]")
    ax.set_ylabel("J_osc [mm]")
    ax.set_title("Pareto front" + (" vs grid" if grid_F is not None else ""), fontsize=10)
    ax.legend(fontsize=8)
    return _save(fig, path)


def hypervolume_history(result: OptimizeResult, path: Path, grid_F: np.ndarray | None = None) -> Path:
    """Normalised hypervolume of the feasible trials among the first n simulated, over n."""
    spec = result.spec
    sim = result.simulated
    feasible = [r for r in sim if r.feasible]
    fig = Figure(figsize=(6.4, 3.6))
    ax = fig.add_subplot()
    if feasible:
        F = objective_matrix(feasible, spec.objectives)
        sets = [F] + ([grid_F] if grid_F is not None and len(spec.objectives) == 2 and len(grid_F) else [])
        ideal, span = hv.normalise(sets)
        values = hv.history(F, ideal, span)
        index = {r.c: i for i, r in enumerate(sim)}
        xs = [index[r.c] + 1 for r in feasible]
        ax.step(xs + [len(sim)], list(values) + [values[-1]], where="post", color="#e8543f", label="optimize")
        if len(sets) == 2:
            g = hv.normalised_hypervolume([grid_F], ideal, span)[0]
            ax.axhline(g, color="#2b5d8c", linestyle="--", label=f"grid ({len(grid_F)} simulations)")
        ax.legend(fontsize=8)
    ax.set_xlabel("simulated trials")
    ax.set_ylabel("hypervolume (normalised)")
    ax.set_title("Hypervolume of the feasible trials", fontsize=10)
    return _save(fig, path)


def parallel_coordinates(result: OptimizeResult, path: Path) -> Path:
    """Parameters (scaled to their range; choices by index) and objectives of the Pareto set."""
    spec = result.spec
    cand = result.candidates
    names = [p.label for p in spec.parameters] + list(spec.objectives)
    fig = Figure(figsize=(1.4 * len(names) + 2, 4.2))
    ax = fig.add_subplot()
    if cand:
        cols = []
        for p in spec.parameters:
            if p.categorical:
                cols.append([p.choices.index(r.params[p.key]) / max(1, len(p.choices) - 1) for r in cand])
            else:
                cols.append([(r.params[p.key] - p.low) / (p.high - p.low) for r in cand])
        F = objective_matrix(cand, spec.objectives)
        lo, hi = F.min(axis=0), F.max(axis=0)
        cols += list(((F - lo) / np.where(hi > lo, hi - lo, 1.0)).T)
        M = np.array(cols).T
        shade = (M[:, len(spec.parameters)] if len(M) > 1 else np.zeros(1))
        for row, s in zip(M, shade, strict=True):
            ax.plot(range(len(names)), row, color=(0.9 * s, 0.3, 0.9 * (1 - s)), alpha=0.8, linewidth=1.2)
    ax.set_xticks(range(len(names)), names, fontsize=8)
    ax.set_ylim(-0.05, 1.05)
    ax.set_ylabel("parameter range / objective range of the set")
    ax.set_title(f"Pareto set, {len(cand)} designs (colour: J_m)", fontsize=10)
    return _save(fig, path)


def write_figures(result: OptimizeResult, out_dir: Path, grid_F: np.ndarray | None = None) -> dict[str, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return {"pareto": pareto_front(result, out_dir / FIGURES["pareto"], grid_F),
            "hypervolume": hypervolume_history(result, out_dir / FIGURES["hypervolume"], grid_F),
            "parallel": parallel_coordinates(result, out_dir / FIGURES["parallel"])}
