"""DIR/report.md of an optimisation: the chosen design with the reason, the search settings, the
hypervolume (against a grid study with --compare), the figures and the Pareto set."""

import math
import os
from pathlib import Path

import numpy as np

from flexrobot_sim.optimize import hypervolume as hv
from flexrobot_sim.optimize.results import OptimizeResult, TrialRow, objective_matrix

SAMPLER_NAMES = {"nsga2": "NSGA-II", "tpe": "multi-objective TPE"}


def _life(r: TrialRow) -> str:
    if r.lifetime_h is None:
        return r.fatigue_status or ""
    return "infinite" if math.isinf(r.lifetime_h) else f"{r.lifetime_h:.4g}"


def describe_trial(result: OptimizeResult, r: TrialRow) -> str:
    """'trial 12 (t1 = 2.5 mm, a1 = 31 mm)' in the parameters' display units."""
    return f"trial {r.c} (" + ", ".join(f"{p.label} = {p.display(r.params[p.key])}"
                                        for p in result.spec.parameters) + ")"


def _table(result: OptimizeResult, rows: list[TrialRow]) -> list[str]:
    params = result.spec.parameters
    head = ["trial", *(f"{p.label} [{p.unit}]" if p.unit else p.label for p in params), "mass [kg]", "J_m [%]",
            "J_osc [mm]", "lifetime [h]", "feasible", "Pareto", "status"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [f"**{r.c}**" if r.chosen else str(r.c),
                 *(p.display(r.params[p.key]).removesuffix(f" {p.unit}") if p.unit else str(r.params[p.key])
                   for p in params),
                 "" if r.mass_kg is None else f"{r.mass_kg:.4f}",
                 "" if r.J_m_percent is None else f"{r.J_m_percent:+.2f}",
                 "" if r.J_osc_m is None else f"{r.J_osc_m * 1e3:.4g}", _life(r),
                 "yes" if r.feasible else "", "yes" if r.pareto else "", r.status.replace("|", "/")]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def render_report(result: OptimizeResult, figures: dict[str, Path], out_dir: Path, grid_F=None,
                  seed: int | None = None) -> str:
    spec, study = result.spec, result.spec.study
    rel = {k: os.path.relpath(p, out_dir) for k, p in figures.items()}
    L = [f"# Design optimisation: {study.name}", ""]
    if study.description:
        L += [study.description.strip(), ""]
    L += [f"Multi-objective search (optuna {SAMPLER_NAMES[spec.sampler]}, ask/tell) over the parameters below with "
          "the study's load case, criteria and fatigue stage (paper Algorithms 1 and 2); the lifetime of every "
          "simulated trial is estimated and " + ("must meet the required life (a constraint of the search)."
                                                 if spec.required_life_h > 0 else "reported (no life requirement)."),
          ""]
    L += ["## Chosen design", ""]
    c = result.chosen
    if c is not None:
        L += [f"**{describe_trial(result, c)}**: mass {c.mass_kg:.4f} kg, J_m = {c.J_m_percent:+.2f} %, "
              f"J_osc = {c.J_osc_m * 1e3:.4g} mm, estimated lifetime {_life(c)}"
              f"{'' if _life(c) == 'infinite' else ' h'}.", ""]
    else:
        L += ["**No design chosen.**", ""]
    L += [f"Reason: {result.reason}.", ""]
    L += ["## Search", ""]
    for p in spec.parameters:
        if p.categorical:
            rng = "choices " + ", ".join(str(v) for v in p.choices)
        else:
            rng = f"{p.display(p.low)} to {p.display(p.high)}" + (f", step {p.display(p.step)}" if p.step else "") \
                + (", log scale" if p.log else "")
        L.append(f"- parameter {p.label} = `{p.key}`: {rng}")
    n_sim = len(result.simulated)
    L += [f"- objectives: {', '.join(spec.objectives)} ("
          + ("lifetime maximised, the others minimised" if "lifetime" in spec.objectives else "minimised") + ")",
          (f"- required life: {spec.required_life_h:g} h (constraint)" if spec.required_life_h > 0 else
           "- required life: none (required_life_h 0; every lifetime is still estimated)")
          + f"; m_0 = {result.m0_kg:.4f} kg",
          "- constraints: " + ("; ".join(f"`{e.text}`" for e in study.constraints) if study.constraints else "none"),
          f"- sampler: {SAMPLER_NAMES[spec.sampler]}, " + ("population" if spec.sampler == "nsga2" else "random start-up trials")
          + f" {spec.population}, seed {seed if seed is not None else spec.seed}",
          f"- trials: {n_sim} simulated ({result.counts.get('ok', 0)} ok, {result.counts.get('error', 0)} failed), "
          f"{result.counts.get('skipped', 0)} points pruned by the constraints; "
          f"{sum(r.feasible for r in result.rows)} feasible, {len(result.candidates)} Pareto-optimal"]
    feasible = [r for r in result.rows if r.feasible]
    if feasible:
        value = hv.normalised_hypervolume([objective_matrix(feasible, spec.objectives)])[0]
        L.append(f"- hypervolume of the feasible trials: {value:.4f} (objectives normalised to their front's "
                 f"ideal 0 and nadir 1, reference point {hv.REFERENCE:g})")
    if grid_F is not None:
        ok = [r for r in result.rows if r.ok]
        F = np.array([[r.J_m_percent, r.J_osc_m] for r in ok]).reshape(-1, 2)
        if len(F) and len(grid_F):
            cmp = hv.compare_fronts(F, grid_F)
            L.append(f"- against the grid ({len(grid_F)} simulations), (J_m, J_osc) of every simulated design, "
                     f"one normalisation: hypervolume {cmp['hv_search']:.4f} vs {cmp['hv_grid']:.4f} "
                     f"({cmp['ratio'] * 100:.1f} %); {len(cmp['undominated'])} of the search's front "
                     f"not dominated by any grid point")
    L += ["", "## Figures", ""]
    captions = {"pareto": "Pareto front" + (" with the grid's front" if grid_F is not None else ""),
                "hypervolume": "hypervolume against the number of trials",
                "parallel": "parallel coordinates of the Pareto set"}
    for key, cap in captions.items():
        if key in rel:
            L += [f"![{cap}]({rel[key]})", "", f"*{cap}*", ""]
    L += ["## Pareto set", ""]
    L += _table(result, result.candidates) if result.candidates else ["(none)"]
    L += ["", "## All trials", ""]
    L += _table(result, result.rows)
    L += ["", "Per-trial runs: `runs/tNNNN.mcap`; all numbers: `trials.csv` (SI units).", ""]
    return "\n".join(L)


def write_report(result: OptimizeResult, path: Path, figures: dict[str, Path], out_dir: Path, grid_F=None,
                 seed: int | None = None) -> Path:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_text(render_report(result, figures, Path(out_dir), grid_F, seed))
    tmp.replace(path)
    return path
