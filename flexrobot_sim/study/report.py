"""DIR/report.md: the study, its figures, the candidates and the chosen design with the reason."""

import math
import os
from pathlib import Path

from flexrobot_sim.criteria import CRITERIA
from flexrobot_sim.study.results import Row, StudyResult, objective_text


def _num(v, fmt: str) -> str:
    return "" if v is None else format(v, fmt)


def _life(r: Row) -> str:
    if r.lifetime_h is None:
        return r.fatigue_status if r.fatigue_status else ("" if not r.pareto else "not evaluated")
    return "infinite" if math.isinf(r.lifetime_h) else f"{r.lifetime_h:.4g}"


def describe_design(result: StudyResult, r: Row) -> str:
    """'c=3 (t1 = 3 mm, t2 = 1 mm)' in the axes' display units."""
    parts = ", ".join(f"{a.label} = {a.display(r.params[a.key])}" for a in result.spec.axes)
    return f"c={r.c} ({parts})"


def _table(result: StudyResult, rows: list[Row], *, fatigue: bool) -> list[str]:
    axes = result.spec.axes
    extra = [CRITERIA[n] for n in result.spec.objectives if n not in ("J_m", "J_osc_pos_max")]
    head = ["c", *(f"{a.label} [{a.unit}]" if a.unit else a.label for a in axes), "mass [kg]", "J_m [%]",
            "J_osc [mm]", *(f"{c.name} [{c.display_unit}]" for c in extra), "Pareto"]
    if fatigue:
        head += ["lifetime [h]", "critical point", "utilisation"]
    head += ["status"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [f"**{r.c}**" if r.chosen else str(r.c),
                 *(a.display(r.params[a.key]).removesuffix(f" {a.unit}") if a.unit else str(r.params[a.key])
                   for a in axes),
                 _num(r.mass_kg, ".4f"), _num(r.J_m_percent, "+.2f"),
                 _num(None if r.J_osc_m is None else r.J_osc_m * 1e3, ".4g"),
                 *(_num(None if r.objective(c.name) is None else r.objective(c.name) * c.display_factor, ".4g")
                   for c in extra), "yes" if r.pareto else ""]
        if fatigue:
            cells += [_life(r), r.critical_point or "", _num(r.utilisation, ".3f")]
        cells += [r.status.replace("|", "/")]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def render_report(result: StudyResult, figures: dict[str, Path], out_dir: Path) -> str:
    spec = result.spec
    rel = {k: os.path.relpath(p, out_dir) for k, p in figures.items()}
    L = [f"# Design study: {spec.name}", ""]
    if spec.description:
        L += [spec.description.strip(), ""]
    L += [f"Paper Algorithm 1 (grid, load-case simulations, Pareto front of {' and '.join(spec.objectives)}) "
          "followed by Algorithm 2 (critical cutting plane fatigue) on the Pareto candidates.", ""]
    L += ["## Chosen design", ""]
    if result.chosen is not None:
        L += [f"**{describe_design(result, result.chosen)}**: mass {result.chosen.mass_kg:.4f} kg, "
              f"J_m = {result.chosen.J_m_percent:+.2f} %, J_osc = {result.chosen.J_osc_m * 1e3:.4g} mm, "
              + "".join(f"{objective_text(result.chosen, n)}, " for n in spec.objectives
                        if n not in ("J_m", "J_osc_pos_max"))
              + f"estimated lifetime {_life(result.chosen)}"
              f"{'' if _life(result.chosen) == 'infinite' else ' h'}.", ""]
    else:
        L += ["**No design chosen.**", ""]
    L += [f"Reason: {result.reason}.", ""]
    L += ["## Study", ""]
    L += [f"- study file: `{spec.source}`" if spec.source else "- study: built in code",
          f"- robot: `{spec.robot_path}`" if spec.robot_path else "- robot: the shipped default (config/robot.yaml)"]
    for a in spec.axes:
        L.append(f"- parameter {a.label} = `{a.key}`: {', '.join(a.display(v) for v in a.values)}")
    if spec.set:
        L.append("- fixed overrides: " + ", ".join(f"`{k}={v}`" for k, v in spec.set.items()))
    ref = ", ".join(f"`{k}={v}`" for k, v in spec.reference.items()) or "the robot file as is"
    L += [f"- reference (initial) configuration: {ref}; m_0 = {result.m0_kg:.4f} kg",
          "- constraints: " + ("; ".join(f"`{c.text}`" for c in spec.constraints) if spec.constraints else "none"),
          f"- configurations: {len(result.rows)} (numbered first parameter fastest), "
          f"{result.counts.get('ok', 0)} simulated, {result.counts.get('skipped', 0)} skipped, "
          f"{result.counts.get('error', 0)} failed" +
          (f", {result.counts['missing']} missing" if result.counts.get("missing") else ""),
          _load_case_line(spec) + "; cycles: "
          + (str(spec.cycles) if spec.cycles else "as in the robot file")
          + f" after {spec.warmup_cycles} warm-up cycle(s), the last analysed as the periodic steady state "
          "(damage per cycle, lifetime = t_cycle / D_cycle); output rate: "
          + (f"{spec.rate_hz:g} Hz" if spec.rate_hz else "as in the robot file"),
          "- criteria: J_m = (m/m_0 - 1) 100 %, J_osc = J_osc_pos_max = max over t of the end-effector position "
          "error; the Pareto objectives (all minimised): "
          + ", ".join(f"{n} ({CRITERIA[n].label}, {CRITERIA[n].unit})" for n in spec.objectives)
          + f"; settling band of t_settle: {spec.settle_tol_m * 1e3:g} mm; every run criterion is a column "
          "of results.csv (README \"Quality criteria\")",
          f"- fatigue: cutting angles {spec.angles_deg[0]:g}:{spec.angles_deg[1]:g}:{spec.angles_deg[2]:g} deg, "
          f"Haigh {spec.haigh}, Miner {spec.miner}; required life {spec.required_life_h:g} h; "
          "lifetime of a configuration = minimum over its critical points; utilisation = the largest "
          "sigma_a / sigma_D,a* of any counted cycle at the critical point (below 1: no damage, infinite life)", ""]
    L += ["## Figures", ""]
    captions = {"matrix": "Fig. 3 - configuration matrix", "pareto": "Fig. 4 - Pareto front",
                "lifetime": "Fig. 5 - estimated lifetime of the candidates (^ infinite)"}
    for key, cap in captions.items():
        if key in rel:
            L += [f"![{cap}]({rel[key]})", "", f"*{cap}*", ""]
    L += ["## Pareto candidates", ""]
    L += _table(result, result.candidates, fatigue=True) if result.candidates else ["(none)"]
    if spec.multi_case and result.candidates:
        L += ["", "### Each load case of the candidates", "",
              "J_osc and lifetime of each case alone (columns `J_osc_m@<case>`, `lifetime_h@<case>` of "
              "results.csv); the design's J_osc is the maximum over the cases, its lifetime the duty-cycle mix.", ""]
        L += _case_table(result, result.candidates)
    L += ["", "## All configurations", ""]
    L += _table(result, result.rows, fatigue=True)
    skipped = [r for r in result.rows if r.status == "skipped"]
    failed = [r for r in result.rows if r.status.startswith("error")]
    if skipped:
        L += ["", "## Skipped by constraints", ""]
        L += [f"- c={r.c}: {r.note}" for r in skipped]
    if failed:
        L += ["", "## Failed configurations", ""]
        L += [f"- c={r.c}: {r.status}" for r in failed]
    noted = [r for r in result.candidates if r.lifetime_h is not None and r.note]
    if noted:
        L += ["", "## Static strength and steady state of the candidates", "",
              "A point whose largest von Mises stress sqrt(sigma^2 + 3 tau^2) exceeds R_m fails statically "
              "(lifetime 0); above R_e it yields and the elastic fatigue assessment does not hold.", ""]
        L += [f"- c={r.c}: {r.note}" for r in noted]
    runs = "`runs/cNN/<case>.mcap`, one per load case" if spec.multi_case else "`runs/cNN.mcap`"
    L += ["", f"Per-configuration runs: {runs} (same MCAP as `flexrobot simulate -o`); all numbers: "
          "`results.csv` (SI units).", ""]
    return "\n".join(L)


def _load_case_line(spec) -> str:
    if not spec.multi_case:
        return ("- load case: the robot file's representative trajectory q_d(t) (jerk-limited, planned from "
                "kinematic limits, so every configuration follows the same q_d(t))")
    cases = ", ".join(f"{c.name} ({c.trajectory.get('kind', 'double_s')}, {100 * c.share:g} %)"
                      for c in spec.load_cases)
    return (f"- load cases (duty cycle): {cases}; each planned once for the reference configuration and run by "
            "every configuration; J_osc and every criterion = the maximum over the cases; lifetime = "
            "1 / max_p sum_i s_i D_i,p / t_i (Palmgren-Miner over the operating time)")


def _case_table(result: StudyResult, rows: list[Row]) -> list[str]:
    names = [c.name for c in result.spec.load_cases]
    head = ["c", *(f"J_osc@{n} [mm]" for n in names), *(f"lifetime@{n} [h]" for n in names), "lifetime mix [h]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        josc = [r.cases.get(n, {}).get("J_osc_m") for n in names]
        life = [r.cases.get(n, {}).get("lifetime_h") for n in names]
        cells = [str(r.c), *(_num(None if v is None else v * 1e3, ".4g") for v in josc),
                 *("" if v is None else ("infinite" if math.isinf(v) else f"{v:.4g}") for v in life), _life(r)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def write_report(result: StudyResult, path: Path, figures: dict[str, Path], out_dir: Path) -> Path:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_text(render_report(result, figures, Path(out_dir)))
    tmp.replace(path)
    return path
