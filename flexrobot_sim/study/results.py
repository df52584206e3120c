"""From committed rows to the study result: criteria, Pareto set, final design, results.csv.

J_m = (m(p)/m_0 - 1) 100 % and J_osc = max_t |Delta r_E| (paper sec. 3.2), with the other run
criteria of criteria.py; the candidates are the Pareto set of the study's objectives (default
(J_m, J_osc_pos_max), all minimised, eq. (3)); the final design is the lightest candidate whose
estimated lifetime meets the required life (sec. 5.2).

A study of several load cases (spec.multi_case) rates each configuration by its worst case:
J_osc_m and every other criterion column is the maximum over the cases, lifetime_h the duty-cycle
mix of the cases (fatigue_stage); each case's own values follow the usual columns as
`<column>@<case>` (CASE_COLUMNS: J_osc_m, the other criteria, t_task_s, lifetime_h of the case
alone), so a single-case study's results.csv is unchanged.
"""

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexrobot_common.errors import UserError
from flexrobot_fatigue.series_analysis import TRANSIENT_TOL
from flexrobot_sim.criteria import CRITERIA, RUN_CRITERIA
from flexrobot_sim.study.pareto import pareto_mask
from flexrobot_sim.study.spec import Configuration, StudySpec, plain

# the run criteria other than J_osc_m (criteria.CRITERIA columns), appended after the first columns
CRITERIA_COLUMNS = tuple(CRITERIA[n].column for n in RUN_CRITERIA if CRITERIA[n].column != "J_osc_m")
FIXED_COLUMNS = ("mass_kg", "J_m_percent", "J_osc_m", "pareto", "lifetime_h", "chosen", "status",
                 "t_task_s", "critical_point", "utilisation", "note", *CRITERIA_COLUMNS)
# per load case of a study of several cases, as `<column>@<case>` after FIXED_COLUMNS
CASE_COLUMNS = ("J_osc_m", *CRITERIA_COLUMNS, "t_task_s", "lifetime_h")


@dataclass
class Row:
    """One configuration in the final result (SI; lifetime_h in hours, None = not evaluated)."""

    c: int
    k: tuple[int, ...]
    params: dict
    status: str
    mass_kg: float | None = None
    J_m_percent: float | None = None
    J_osc_m: float | None = None
    t_task_s: float | None = None
    pareto: bool = False
    lifetime_h: float | None = None
    critical_point: str | None = None
    utilisation: float | None = None      # max sigma_a / sigma_D,a* at the critical point (>= 1: damage)
    fatigue_status: str | None = None
    chosen: bool = False
    note: str | None = None
    mcap: str | None = None
    J_osc_rot_max_rad: float | None = None
    J_osc_rms_m: float | None = None
    J_residual_m: float | None = None
    t_settle_s: float | None = None
    J_elastic_m: float | None = None
    cases: dict = field(default_factory=dict)   # several load cases: {case: {CASE_COLUMNS column: value}}

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def objective(self, name: str) -> float | None:
        """The SI value of a criterion (criteria.CRITERIA name) of this row, None if not known."""
        return getattr(self, CRITERIA[name].column)

    def take_run(self, stored: dict, m0_kg: float) -> None:
        """Fill the run's criteria from its committed row (the study store's configs)."""
        self.mass_kg, self.J_osc_m, self.t_task_s = stored["mass_kg"], stored["J_osc_m"], stored["t_task_s"]
        self.J_m_percent = (self.mass_kg / m0_kg - 1.0) * 100.0
        for col, v in (stored.get("criteria") or {}).items():
            if col in CRITERIA_COLUMNS and v is not None:
                setattr(self, col, float(v))
        for case in stored.get("cases") or ():
            values = {"J_osc_m": case.get("J_osc_m"), "t_task_s": case.get("t_task_s"),
                      **{k: v for k, v in (case.get("criteria") or {}).items() if k in CRITERIA_COLUMNS}}
            self.cases.setdefault(case["name"], {}).update(values)

    def take_fatigue(self, f: dict) -> None:
        """Fill the lifetime, critical point and utilisation from its committed fatigue row."""
        self.fatigue_status = f["status"]
        if f["status"] == "ok":
            self.lifetime_h = f["lifetime_s"] / 3600.0
            self.critical_point = f["critical_point"]
            crit = next((p for p in f["points"] if p.get("name") == self.critical_point), {})
            u = crit.get("utilisation")
            self.utilisation = float(u) if u is not None and math.isfinite(u) else None
            self.note = fatigue_note(f["points"]) or self.note
            for name, life_s in case_lifetimes_s(f["points"]).items():
                self.cases.setdefault(name, {})["lifetime_h"] = life_s / 3600.0


def case_lifetimes_s(points: list[dict]) -> dict[str, float]:
    """{case: its lifetime alone (min over the points, s)} of a duty-cycle fatigue row's points."""
    out = {}
    for p in points:
        for case in p.get("cases") or ():
            out[case["name"]] = min(out.get(case["name"], math.inf), case["lifetime_s"])
    return out


@dataclass
class StudyResult:
    spec: StudySpec
    m0_kg: float
    rows: list[Row]
    chosen: Row | None
    reason: str
    counts: dict = field(default_factory=dict)

    @property
    def candidates(self) -> list[Row]:
        """Pareto candidates ordered by J_m (lightest first)."""
        other = next((n for n in self.spec.objectives if n != "J_m"), "J_osc_pos_max")
        return sorted((r for r in self.rows if r.pareto), key=lambda r: (r.J_m_percent, r.objective(other), r.c))


def assemble(spec: StudySpec, configs: list[Configuration], stored: dict[int, dict],
             fatigue: dict[int, dict], m0_kg: float) -> StudyResult:
    """Combine the grid, the committed configuration rows and the fatigue rows."""
    rows = []
    for cfg in configs:
        s = stored.get(cfg.c)
        if cfg.skipped_by is not None:
            rows.append(Row(cfg.c, cfg.k, cfg.params, "skipped", note=f"constraint {cfg.skipped_by}"))
            continue
        if s is None:
            rows.append(Row(cfg.c, cfg.k, cfg.params, "missing"))
            continue
        row = Row(cfg.c, cfg.k, cfg.params, s["status"], mcap=s.get("mcap"))
        if row.ok:
            row.take_run(s, m0_kg)
        rows.append(row)
    mark_pareto(rows, spec.objectives)
    for row in rows:
        f = fatigue.get(row.c)
        if row.pareto and f is not None:
            row.take_fatigue(f)
    chosen, reason = choose(rows, spec.required_life_h, spec.objectives)
    if chosen is not None:
        chosen.chosen = True
    counts = {s: sum(1 for r in rows if _kind(r.status) == s) for s in ("ok", "skipped", "error", "missing")}
    return StudyResult(spec, m0_kg, rows, chosen, reason, counts)


def fatigue_note(points: list[dict]) -> str | None:
    """The candidate's note from its fatigue points: static strength (von Mises above R_m: fails
    statically, lifetime 0; above R_e: yields) and a start transient that has not died away."""
    notes = []
    for verdict, word in (("fails", "fails statically (von Mises > R_m)"), ("yields", "yields (von Mises > R_e)")):
        hit = [p for p in points if p.get("static") == verdict]
        if hit:
            worst = max(hit, key=lambda p: p.get("sigma_v_max_pa") or 0.0)
            notes.append(f"{word} at {', '.join(p['name'] for p in hit)}: "
                         f"{worst['sigma_v_max_pa'] * 1e-6:.4g} MPa")
    change = next((p.get("transient_change") for p in points if p.get("transient_change") is not None), None)
    if change is not None and change > TRANSIENT_TOL:
        notes.append(f"damage per cycle still changes {change * 100:.3g} % between the last two cycles "
                     f"(more warm-up cycles needed)")
    return "; ".join(notes) or None


def _kind(status: str) -> str:
    return "error" if status.startswith("error") else status


def mark_pareto(rows: list[Row], objectives=("J_m", "J_osc_pos_max")) -> None:
    """Set row.pareto on the non-dominated ok rows of the objectives (criteria.CRITERIA names).
    A row whose objectives are not all known (a run stored before its criteria) takes no part."""
    ok = [r for r in rows if r.ok and all(r.objective(n) is not None for n in objectives)]
    if not ok:
        return
    mask = pareto_mask(np.array([[r.objective(n) for n in objectives] for r in ok]))
    for r, m in zip(ok, mask, strict=True):
        r.pareto = bool(m)


def objective_text(row: Row, name: str) -> str:
    """'J_residual = 1.234 mm': a criterion of a row in its display unit (criteria.CRITERIA)."""
    c = CRITERIA[name]
    v = row.objective(name)
    if v is None:
        return f"{name} = (not known)"
    return f"{name} = {v * c.display_factor:{'+.2f' if name == 'J_m' else '.4g'}} {c.display_unit}"


def _hours(h: float | None) -> str:
    if h is None:
        return "not evaluated"
    return "infinite" if math.isinf(h) else f"{h:.4g} h"


def choose(rows: list[Row], required_life_h: float, objectives=("J_m", "J_osc_pos_max")) -> tuple[Row | None, str]:
    """The lightest Pareto candidate whose lifetime >= required_life_h, and why."""
    cands = sorted((r for r in rows if r.pareto), key=lambda r: (r.mass_kg, r.J_osc_m, r.c))
    if not cands:
        return None, "no configuration was simulated successfully, so there is no Pareto candidate"
    evaluated = [r for r in cands if r.lifetime_h is not None]
    meeting = [r for r in evaluated if r.lifetime_h >= required_life_h]
    if not meeting:
        failed = [r for r in cands if r.lifetime_h is None]
        if not evaluated:
            return None, (f"the lifetime of no Pareto candidate could be estimated "
                          f"({', '.join(f'c={r.c}: {r.fatigue_status}' for r in failed)})")
        best = max(evaluated, key=lambda r: r.lifetime_h)
        return None, (f"no Pareto candidate reaches the required life of {required_life_h:g} h; the "
                      f"longest-lived is c={best.c} with {_hours(best.lifetime_h)}")
    pick = meeting[0]
    lighter = cands[:cands.index(pick)]    # sorted by mass: these are lighter and fall short
    shown = ["J_m", *(n for n in objectives if n != "J_m")]
    why = (f"c={pick.c} is the lightest Pareto candidate ({', '.join(objective_text(pick, n) for n in shown)}) "
           f"whose estimated lifetime ({_hours(pick.lifetime_h)}) meets the required {required_life_h:g} h")
    if lighter:
        why += "; the lighter candidates fall short: " + ", ".join(
            f"c={r.c} ({_hours(r.lifetime_h) if r.lifetime_h is not None else r.fatigue_status})"
            for r in lighter)
    return pick, why


def csv_value(v) -> str:
    """Exact, round-trippable CSV text: repr for floats, 'inf' for infinity, '' for None."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "inf" if math.isinf(v) else repr(v)
    if isinstance(v, tuple | list):
        return json.dumps(plain(v))
    return str(v)


def _case_fields(spec: StudySpec) -> list[tuple[str, str]]:
    """(case name, CASE_COLUMNS column) of every per-case column, in column order ([] for a single-case study)."""
    if not spec.multi_case:
        return []
    return [(case.name, col) for case in spec.load_cases for col in CASE_COLUMNS]


def case_columns(spec: StudySpec) -> list[str]:
    """The per-case columns `<column>@<case>` ([] for a single-case study)."""
    return [f"{col}@{name}" for name, col in _case_fields(spec)]


def columns(spec: StudySpec) -> list[str]:
    return ["c", *spec.keys, *FIXED_COLUMNS, *case_columns(spec)]


def to_csv(result: StudyResult) -> str:
    """results.csv text: one row per configuration in order of c."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns(result.spec))
    for r in result.rows:
        w.writerow([r.c, *(csv_value(r.params[k]) for k in result.spec.keys), csv_value(r.mass_kg),
                    csv_value(r.J_m_percent), csv_value(r.J_osc_m), int(r.pareto), csv_value(r.lifetime_h),
                    int(r.chosen), r.status, csv_value(r.t_task_s), csv_value(r.critical_point), csv_value(r.utilisation),
                    csv_value(r.note), *(csv_value(getattr(r, col)) for col in CRITERIA_COLUMNS),
                    *(csv_value(r.cases.get(name, {}).get(col)) for name, col in _case_fields(result.spec))])
    return buf.getvalue()


def write_csv(result: StudyResult, path: Path) -> Path:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_text(to_csv(result))
    tmp.replace(path)
    return path


def read_csv(path: Path) -> list[dict]:
    """results.csv rows as dicts of strings (for tests and the review tool)."""
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def csv_text(v) -> str:
    """A value as results.csv writes it (csv_value): the key for matching a study axis value to its cell."""
    return csv_value(v)


def read_table(path: Path) -> tuple[list[str], list[str], list[dict]]:
    """results.csv as (parameter keys in column order, the header, rows as dicts of strings);
    UserError naming the file when it lacks the configuration number or a column every study
    writes (the first seven of FIXED_COLUMNS: older studies lack the later ones)."""
    path = Path(path)
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        header = list(reader.fieldnames or [])
        missing = [c for c in ("c", *FIXED_COLUMNS[:7]) if c not in header]
        if missing:
            raise UserError(f"{str(path)!r}: missing column(s) {', '.join(missing)}")
        rows = list(reader)
    return header[1:header.index(FIXED_COLUMNS[0])], header, rows
