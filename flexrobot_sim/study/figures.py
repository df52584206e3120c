"""Static study figures (matplotlib Agg, no pyplot state): the configuration matrix (paper
Fig. 3), the Pareto front labelled with configuration numbers (Fig. 4) and the estimated
lifetime of every candidate, infinite ones marked (Fig. 5)."""

import itertools
import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch, Rectangle

from flexrobot_sim.criteria import CRITERIA, DEFAULT_OBJECTIVES
from flexrobot_sim.study.results import Row, StudyResult

FIGURES = {"matrix": "configuration_matrix.png", "pareto": "pareto_front.png", "lifetime": "lifetime.png"}
_COLOURS = {"chosen": "#f2b701", "pareto": "#e8543f", "ok": "#d9d9d9", "skipped": "#ffffff",
            "error": "#6b6b6b", "missing": "#ffffff"}
_DPI = 130


def _category(r: Row) -> str:
    if r.chosen:
        return "chosen"
    if r.pareto:
        return "pareto"
    return "error" if r.status.startswith("error") else r.status


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=_DPI, metadata={"Software": None}, bbox_inches="tight")
    return path


def configuration_matrix(result: StudyResult, path: Path) -> Path:
    """Fig. 3: configuration numbers on the grid; columns = first parameter, rows = the others."""
    axes = result.spec.axes
    a1 = axes[0]
    others = axes[1:]
    row_keys = list(itertools.product(*(range(len(a.values)) for a in others))) if others else [()]
    # product varies the last fastest; order rows by c (second axis fastest) for reading bottom-up
    row_keys.sort(key=lambda k: tuple(reversed(k)))
    ncol, nrow = len(a1.values), len(row_keys)
    by_k = {r.k: r for r in result.rows}
    fig = Figure(figsize=(1.0 + 0.75 * ncol + (1.2 if len(others) > 1 else 0), 1.2 + 0.6 * nrow))
    ax = fig.add_subplot()
    for j, rk in enumerate(row_keys):
        for i in range(ncol):
            r = by_k[(i, *rk)]
            cat = _category(r)
            ax.add_patch(Rectangle((i - 0.5, j - 0.5), 1, 1, facecolor=_COLOURS[cat], edgecolor="black",
                                   hatch="//" if cat in ("skipped", "missing") else None, linewidth=0.8))
            ax.text(i, j, str(r.c), ha="center", va="center", fontsize=9,
                    color="white" if cat == "error" else "black",
                    fontweight="bold" if r.pareto else "normal")
    if len(others) == 1 and list(others[0].values) == list(a1.values):
        # the paper's red line: above it the second parameter exceeds the first
        xs, ys = [-0.5], [0.5]
        for i in range(ncol):
            xs += [i + 0.5, i + 0.5]
            ys += [i + 0.5, min(i + 1.5, nrow - 0.5)]
        ax.plot(xs, ys, color="red", linewidth=2.0, label=f"above: {others[0].label} > {a1.label}")
    ax.set_xlim(-0.5, ncol - 0.5)
    ax.set_ylim(-0.5, nrow - 0.5)
    ax.set_xticks(range(ncol), [a1.display(v) for v in a1.values], fontsize=8)
    ax.set_yticks(range(nrow), [", ".join(a.display(a.values[k]) for a, k in zip(others, rk, strict=True))
                                for rk in row_keys] if others else [""], fontsize=8)
    ax.set_xlabel(a1.label)
    ax.set_ylabel(", ".join(a.label for a in others))
    ax.set_aspect("equal")
    present = sorted({_category(r) for r in result.rows}, key=list(_COLOURS).index)
    ax.legend(handles=ax.get_lines() + [Patch(facecolor=_COLOURS[c], edgecolor="black", hatch="//" if c in ("skipped", "missing")
                             else None, label=c) for c in present],
              loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    ax.set_title(f"Configuration matrix (c = k1 + {ncol} k2 + 1)" if len(axes) == 2 else "Configuration matrix",
                 fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def pareto_front(result: StudyResult, path: Path) -> Path:
    """Fig. 4: the second objective over the first (default J_osc over J_m) for every simulated
    configuration, labelled with c; axes labelled by the criteria (criteria.CRITERIA)."""
    cx, cy = (CRITERIA[n] for n in result.spec.objectives[:2])

    def X(r):
        return r.objective(cx.name) * cx.display_factor

    def Y(r):
        return r.objective(cy.name) * cy.display_factor

    ok = [r for r in result.rows if r.ok and r.objective(cx.name) is not None and r.objective(cy.name) is not None]
    fig = Figure(figsize=(7.0, 5.0))
    ax = fig.add_subplot()
    if not ok:
        ax.text(0.5, 0.5, "no configuration simulated successfully", ha="center", transform=ax.transAxes)
        return _save(fig, path)
    if len(result.spec.axes) >= 2:
        # lines of constant parameters except the second (paper: 1-7-13-19-25-31 share t1)
        groups = {}
        for r in ok:
            groups.setdefault(r.k[:1] + r.k[2:], []).append(r)
        for members in groups.values():
            members.sort(key=lambda r: r.k[1])
            ax.plot([X(r) for r in members], [Y(r) for r in members], color="#b0b0b0",
                    linewidth=0.7, zorder=1)
    # the front in the plotted pair (with more than two objectives, the rest are not drawn)
    cands = sorted((r for r in result.candidates if r in ok), key=lambda r: (X(r), Y(r), r.c))
    ax.scatter([X(r) for r in ok], [Y(r) for r in ok], s=18, color="#606060", zorder=2,
               label="configuration")
    ax.step([X(r) for r in cands], [Y(r) for r in cands], where="post", color=_COLOURS["pareto"],
            linewidth=1.2, zorder=3)
    ax.scatter([X(r) for r in cands], [Y(r) for r in cands], s=36, color=_COLOURS["pareto"],
               zorder=4, label="Pareto candidate")
    if result.chosen is not None and result.chosen in ok:
        ax.scatter([X(result.chosen)], [Y(result.chosen)], s=220, marker="*",
                   color=_COLOURS["chosen"], edgecolor="black", zorder=5, label=f"chosen (c={result.chosen.c})")
    for r in ok:
        ax.annotate(str(r.c), (X(r), Y(r)), xytext=(3, 3), textcoords="offset points",
                    fontsize=7, fontweight="bold" if r.pareto else "normal")
    ys = np.array([Y(r) for r in ok])
    if ys.min() > 0 and ys.max() / ys.min() > 30:
        ax.set_yscale("log")
    ax.set_xlabel(cx.axis_label())
    ax.set_ylabel(cy.axis_label())
    default = tuple(result.spec.objectives) == DEFAULT_OBJECTIVES
    ax.set_title("Pareto front: end-effector oscillation over mass change" if default else
                 f"Pareto front: {cy.name} over {cx.name}", fontsize=10)
    ax.grid(True, linewidth=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def lifetime_bars(result: StudyResult, path: Path) -> Path:
    """Fig. 5: estimated lifetime per candidate (h, log); infinite ones as full bars with a ^."""
    cands = result.candidates
    fig = Figure(figsize=(max(4.5, 1.0 + 0.6 * len(cands)), 4.2))
    ax = fig.add_subplot()
    required = result.spec.required_life_h
    finite = [r.lifetime_h for r in cands if r.lifetime_h is not None and math.isfinite(r.lifetime_h)
              and r.lifetime_h > 0]
    lo = min([required, *finite]) / 10.0
    hi = max([required, *finite]) * 30.0
    x = np.arange(len(cands))
    for i, r in enumerate(cands):
        colour = _COLOURS["chosen"] if r.chosen else _COLOURS["pareto"]
        if r.lifetime_h is None:
            ax.plot([i], [lo * 3], marker="x", color="black", markersize=9)
        elif math.isinf(r.lifetime_h):
            ax.bar([i], [hi - lo], bottom=lo, color=colour, alpha=0.35, edgecolor=colour, hatch="..")
            ax.plot([i], [hi / 2.5], marker="^", color="black", markersize=9)
        else:
            ax.bar([i], [max(r.lifetime_h, lo) - lo], bottom=lo, color=colour, edgecolor="black", linewidth=0.5)
    ax.axhline(required, color="black", linestyle="--", linewidth=1.0, label=f"required {required:g} h")
    ax.plot([], [], marker="^", color="black", linestyle="none", label="infinite (no damage)")
    if any(r.lifetime_h is None for r in cands):
        ax.plot([], [], marker="x", color="black", linestyle="none", label="not evaluated")
    ax.set_yscale("log")
    ax.set_ylim(lo, hi)
    ax.set_xticks(x, [str(r.c) for r in cands])
    ax.set_xlabel("candidate configuration c (lightest first)")
    ax.set_ylabel("estimated lifetime [h]")
    ax.set_title("Estimated lifetime of the Pareto candidates", fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return _save(fig, path)


def write_figures(result: StudyResult, fig_dir: Path) -> dict[str, Path]:
    """Write the three figures; returns {name: path}."""
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    return {"matrix": configuration_matrix(result, fig_dir / FIGURES["matrix"]),
            "pareto": pareto_front(result, fig_dir / FIGURES["pareto"]),
            "lifetime": lifetime_bars(result, fig_dir / FIGURES["lifetime"])}
