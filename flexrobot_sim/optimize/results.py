"""From committed trials to the optimisation result: criteria, feasibility, Pareto set, the chosen
design and DIR/trials.csv.

The criteria are the study's (J_m from the same m_0, J_osc, the lifetime of Algorithm 2 at
every critical point, flexrobot_sim.study.results); a trial is feasible when it was simulated,
its lifetime was estimated and it meets required_life_h; the Pareto set is the non-dominated
feasible trials of the objectives (lifetime, when an objective, maximised); the chosen design
is the study's rule (results.choose): the lightest Pareto design meeting the required life.
"""

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexrobot_common.errors import UserError
from flexrobot_sim.criteria import criterion
from flexrobot_sim.optimize.space import MAXIMISED, OBJECTIVE_COLUMNS, OptimizeSpec
from flexrobot_sim.study.pareto import pareto_mask
from flexrobot_sim.study.results import CRITERIA_COLUMNS, Row, choose, csv_value

TRIAL_COLUMNS = ("mass_kg", "J_m_percent", "J_osc_m", "lifetime_h", "feasible", "pareto", "chosen", "status",
                 "critical_point", "utilisation", "t_task_s", "mcap", "note", *CRITERIA_COLUMNS)
# a maximised lifetime becomes the minimised -log10(lifetime_h), clipped so infinite life (no
# damage) and static failure (lifetime 0) stay finite and order-preserving
LIFE_CLIP_H = (1e-6, 1e12)


@dataclass
class TrialRow(Row):
    """One trial: the study's Row (c = trial number) and whether it meets the required life."""

    feasible: bool = False


@dataclass
class OptimizeResult:
    spec: OptimizeSpec
    m0_kg: float
    rows: list[TrialRow]
    chosen: TrialRow | None
    reason: str
    counts: dict = field(default_factory=dict)

    @property
    def candidates(self) -> list[TrialRow]:
        """The Pareto set, lightest first."""
        return sorted((r for r in self.rows if r.pareto), key=lambda r: (r.J_m_percent, r.J_osc_m, r.c))

    @property
    def simulated(self) -> list[TrialRow]:
        return [r for r in self.rows if r.status != "skipped"]


def objective(row: Row, name: str) -> float:
    """The minimised value of one objective of a simulated row."""
    value = getattr(row, OBJECTIVE_COLUMNS[name])
    if name in MAXIMISED:
        return -math.log10(min(max(value, LIFE_CLIP_H[0]), LIFE_CLIP_H[1]))
    return float(value)


def objective_matrix(rows: list[Row], names) -> np.ndarray:
    return np.array([[objective(r, n) for n in names] for r in rows], dtype=float).reshape(len(rows), len(names))


def assemble(spec: OptimizeSpec, stored: dict[int, dict], fatigue: dict[int, dict], m0_kg: float) -> OptimizeResult:
    """Combine the committed trial rows (the study store's configs) and their fatigue rows."""
    rows = []
    for n in sorted(stored):
        s = stored[n]
        r = TrialRow(c=n, k=(n,), params=s["params"], status=s["status"], mcap=s.get("mcap"), note=s.get("note"))
        if r.ok:
            r.take_run(s, m0_kg)
            f = fatigue.get(n)
            if f is not None:
                r.take_fatigue(f)
            r.feasible = (r.lifetime_h is not None and r.lifetime_h >= spec.required_life_h
                          and all(getattr(r, OBJECTIVE_COLUMNS[o]) is not None for o in spec.objectives))
        rows.append(r)
    feasible = [r for r in rows if r.feasible]
    if feasible:
        for r, m in zip(feasible, pareto_mask(objective_matrix(feasible, spec.objectives)), strict=True):
            r.pareto = bool(m)
    if feasible:
        chosen, reason = choose(rows, spec.required_life_h, [criterion(o).name for o in spec.objectives if o not in MAXIMISED])
        reason = reason.replace("c=", "trial ").replace("Pareto candidate", "Pareto design")
    else:
        chosen, reason = None, _no_feasible(rows, spec.required_life_h)
    if chosen is not None:
        chosen.chosen = True
    kinds = {"ok": 0, "skipped": 0, "error": 0}
    for r in rows:
        kinds["error" if r.status.startswith("error") else r.status] += 1
    return OptimizeResult(spec, m0_kg, rows, chosen, reason, kinds)


def _no_feasible(rows: list[TrialRow], required_life_h: float) -> str:
    lived = [r for r in rows if r.lifetime_h is not None]
    if not lived:
        return "no trial was simulated and assessed successfully, so there is no Pareto design"
    best = max(lived, key=lambda r: r.lifetime_h)
    return (f"no trial reaches the required life of {required_life_h:g} h; the longest-lived is trial {best.c} "
            f"with {best.lifetime_h:.4g} h")


def to_csv(result: OptimizeResult) -> str:
    """trials.csv text: one row per trial in order of its number (SI; lifetime in hours)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    keys = result.spec.keys
    w.writerow(["number", *keys, *TRIAL_COLUMNS])
    for r in result.rows:
        w.writerow([r.c, *(csv_value(r.params.get(k)) for k in keys), csv_value(r.mass_kg), csv_value(r.J_m_percent),
                    csv_value(r.J_osc_m), csv_value(r.lifetime_h), int(r.feasible), int(r.pareto), int(r.chosen), r.status,
                    csv_value(r.critical_point), csv_value(r.utilisation), csv_value(r.t_task_s), csv_value(r.mcap), csv_value(r.note),
                    *(csv_value(getattr(r, col)) for col in CRITERIA_COLUMNS)])
    return buf.getvalue()


def write_csv(result: OptimizeResult, path: Path) -> Path:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_text(to_csv(result))
    tmp.replace(path)      # never a half-written trials.csv
    return path


def read_trials(path: Path) -> tuple[list[str], list[dict]]:
    """trials.csv as (parameter keys in column order, rows as dicts of strings with the trial
    number under "c", as a study's results.csv); UserError naming the file when a column is missing."""
    path = Path(path)
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        header = list(reader.fieldnames or [])
        missing = [c for c in ("number", *TRIAL_COLUMNS[:8]) if c not in header]
        if missing:
            raise UserError(f"{str(path)!r}: missing column(s) {', '.join(missing)}")
        rows = [{("c" if k == "number" else k): v for k, v in d.items()} for d in reader]
    return header[1:header.index("mass_kg")], rows
