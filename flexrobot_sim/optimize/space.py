"""The `optimize:` section of a study file: parameter space, objectives, budget (issue 14).

    study:
      ...                               # robot, set, reference, constraints, simulate, fatigue as for a grid
      optimize:
        trials: 200                     # simulations (points pruned by the constraints do not count)
        seed: 1
        population: 20                  # TPE: its random start-up trials (nsga2: the population size)
        sampler: tpe                    # the default, optuna's multi-objective TPE; or nsga2 (NSGA-II)
        objectives: [J_m, J_osc]        # or [J_m, J_osc, lifetime] (lifetime maximised)
        required_life_h: 20000          # default: study.fatigue.required_life_h; 0: no life requirement
        parameters:
          - {key: links.1.section.t, low: 0.001, high: 0.006, step: 0.0005, unit: mm}
          - {key: links.1.section.a, low: 0.025, high: 0.045, log: true}
          - {key: links.1.material, choices: [EN AW-6082 T6, S355]}

A parameter is continuous (`low`/`high`, optional `log`), stepped (`low`/`high`/`step`: the
values low, low + step, ..., high) or categorical (`choices`). The study's own `parameters`
(its grid) are not used by the search; the study's constraints may name the search's keys.
"""

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexrobot_common.errors import UserError
from flexrobot_common.yaml_file import read_yaml
from flexrobot_sim.criteria import ALIASES, CRITERIA
from flexrobot_sim.study.expr import Expression
from flexrobot_sim.study.spec import DISPLAY_UNITS, StudySpec, check_unique_keys, parse_study

_KEYS = {"trials", "seed", "population", "sampler", "objectives", "required_life_h", "parameters"}
SAMPLERS = ("nsga2", "tpe")
# TPE, not NSGA-II: on the benchmark (benchmarks/optimize_bench.py, README) TPE reaches the grid's
# hypervolume in 200 trials for every seed measured, NSGA-II (10 generations of 20) does not
DEFAULT_SAMPLER = "tpe"
_PARAM_KEYS = {"key", "label", "unit", "low", "high", "log", "step", "choices"}
DEFAULT_TRIALS = 100
DEFAULT_POPULATION = 20
# criterion name -> column of a trial's row: the study's criteria (criteria.CRITERIA, with the
# alias J_osc = J_osc_pos_max) and the fatigue lifetime of the trial
OBJECTIVE_COLUMNS = {**{n: c.column for n, c in CRITERIA.items()},
                     **{a: CRITERIA[n].column for a, n in ALIASES.items()}, "lifetime": "lifetime_h"}
MAXIMISED = {"lifetime"}
# constraint check before anything runs: this many seeded samples of the space, plus its corners
CHECK_SAMPLES = 4096
CHECK_SEED = 0
_MAX_CORNER_DIMS = 12


@dataclass(frozen=True)
class Parameter:
    """One search dimension (SI values): continuous, stepped or categorical."""

    key: str
    label: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    choices: tuple | None = None

    @property
    def categorical(self) -> bool:
        return self.choices is not None

    def snap(self, value):
        """A sampled value on the parameter's grid (a step multiple from low), without float noise."""
        if self.categorical:
            return value
        v = float(value)
        if self.step is not None:
            v = self.low + round((v - self.low) / self.step) * self.step
        return float(f"{min(max(v, self.low), self.high):.12g}")

    def display(self, value) -> str:
        if self.categorical or not isinstance(value, int | float):
            return str(value)
        return f"{value * DISPLAY_UNITS[self.unit]:.4g} {self.unit}".rstrip()

    def sample(self, rng: np.random.Generator, n: int) -> list:
        """n points drawn uniformly (log-uniformly with log; uniform over the steps with step)."""
        if self.categorical:
            return [self.choices[i] for i in rng.integers(0, len(self.choices), n)]
        if self.step is not None:
            count = round((self.high - self.low) / self.step) + 1
            return [self.snap(self.low + i * self.step) for i in rng.integers(0, count, n)]
        if self.log:
            return list(np.exp(rng.uniform(math.log(self.low), math.log(self.high), n)))
        return list(rng.uniform(self.low, self.high, n))

    def corners(self) -> list:
        return list(self.choices) if self.categorical else [self.low, self.high]


@dataclass(frozen=True)
class OptimizeSpec:
    """A study file with an `optimize:` section: the study (robot, load case, reference m_0,
    constraints, fatigue settings) and the search over `parameters`."""

    study: StudySpec
    parameters: tuple[Parameter, ...]
    objectives: tuple[str, ...]
    required_life_h: float
    trials: int
    seed: int
    population: int
    sampler: str
    canonical: dict

    @property
    def keys(self) -> list[str]:
        return [p.key for p in self.parameters]

    def columns(self) -> list[str]:
        """Row columns of the objectives, in order."""
        return [OBJECTIVE_COLUMNS[o] for o in self.objectives]

    def failed_constraint(self, params: Mapping) -> str | None:
        """The first study constraint the point violates (None: feasible, to be simulated)."""
        env = {**self.study.set, **params}
        return next((e.text for e in self.study.constraints if not truth(e, env)), None)

    def check_constraints(self) -> None:
        """UserError when no point of the space satisfies the constraints: CHECK_SAMPLES seeded
        samples plus every corner of the box (all combinations of low/high and of the choices,
        up to 2^12 corners) are tried; a region smaller than that is reported as empty."""
        if not self.study.constraints:
            return
        rng = np.random.default_rng(CHECK_SEED)
        cols = [p.sample(rng, CHECK_SAMPLES) for p in self.parameters]
        points = [dict(zip(self.keys, vals, strict=True)) for vals in zip(*cols, strict=True)]
        if len(self.parameters) <= _MAX_CORNER_DIMS:
            grids = np.meshgrid(*[np.arange(len(p.corners())) for p in self.parameters], indexing="ij")
            for idx in zip(*(g.ravel() for g in grids), strict=True):
                points.append({p.key: p.corners()[i] for p, i in zip(self.parameters, idx, strict=True)})
        if all(self.failed_constraint(pt) is not None for pt in points):
            rules = "; ".join(repr(e.text) for e in self.study.constraints)
            raise UserError(f"optimize: the constraints ({rules}) exclude every one of {len(points)} sampled "
                            f"points of the parameter space: nothing to simulate")


def truth(expr: Expression, env) -> bool:
    value = expr(env)
    if not isinstance(value, bool):
        raise UserError(f"constraint {expr.text!r} is not a comparison (it gives {value!r})")
    return value


def _unknown(d: Mapping, allowed: set[str], where: str) -> None:
    extra = sorted(set(d) - allowed)
    if extra:
        raise UserError(f"{where}: unknown key {extra[0]!r} (known: {', '.join(sorted(allowed))})")


def _finite(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise UserError(f"{where} must be a finite number, got {v!r}")
    return float(v)


def _int(v, where: str, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise UserError(f"{where} must be an integer >= {minimum}, got {v!r}")
    return v


def parse_parameter(raw, i: int) -> Parameter:
    where = f"study.optimize.parameters[{i}]"
    if not isinstance(raw, Mapping):
        raise UserError(f"{where} must be a mapping with key and low/high or choices")
    _unknown(raw, _PARAM_KEYS, where)
    key = raw.get("key")
    if not isinstance(key, str) or not key.strip():
        raise UserError(f"{where}.key must be a robot dotted key such as links.1.section.t")
    where = f"optimize parameter {key!r}"
    unit = str(raw.get("unit", "") or "")
    if unit not in DISPLAY_UNITS:
        raise UserError(f"{where}: unknown display unit {unit!r} (known: {', '.join(DISPLAY_UNITS)})")
    label = str(raw.get("label") or key)
    if "choices" in raw:
        if any(k in raw for k in ("low", "high", "log", "step")):
            raise UserError(f"{where}: give either choices or low/high (with step or log), not both")
        choices = raw["choices"]
        if not isinstance(choices, list) or not choices:
            raise UserError(f"{where}: choices must be a non-empty list")
        for c in choices:
            if not isinstance(c, str | int | float | bool) or (isinstance(c, float) and not math.isfinite(c)):
                raise UserError(f"{where}: choice {c!r} must be a number, a string or true/false")
        if len(set(choices)) != len(choices):
            raise UserError(f"{where}: repeated choice in {choices}")
        return Parameter(key, label, unit, choices=tuple(choices))
    if "low" not in raw or "high" not in raw:
        raise UserError(f"{where}: give low and high (a range) or choices (categorical)")
    low, high = _finite(raw["low"], f"{where} low"), _finite(raw["high"], f"{where} high")
    if not low < high:
        raise UserError(f"{where}: low ({low:g}) must be below high ({high:g})")
    log = raw.get("log", False)
    if not isinstance(log, bool):
        raise UserError(f"{where}: log must be true or false, got {log!r}")
    if log and low <= 0:
        raise UserError(f"{where}: a log range needs low > 0, got {low:g}")
    step = None
    if raw.get("step") is not None:
        step = _finite(raw["step"], f"{where} step")
        if step <= 0:
            raise UserError(f"{where}: step must be positive, got {step:g}")
        if log:
            raise UserError(f"{where}: give step or log, not both")
        n = (high - low) / step
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise UserError(f"{where}: high - low ({high - low:g}) is not a whole number of steps of {step:g}")
    return Parameter(key, label, unit, low=low, high=high, log=log, step=step)


def parse_optimize(data, source=None) -> OptimizeSpec:
    """An OptimizeSpec from a parsed study document holding `study.optimize`."""
    s = data.get("study") if isinstance(data, Mapping) else None
    if not isinstance(s, Mapping) or not isinstance(s.get("optimize"), Mapping):
        raise UserError(f"{source or 'study'}: no 'optimize:' section in the study (see README, Optimisation)")
    o = dict(s["optimize"])
    _unknown(o, _KEYS, "study.optimize")
    raw = o.get("parameters")
    if not isinstance(raw, list) or not raw:
        raise UserError("study.optimize.parameters: give at least one parameter")
    params = tuple(parse_parameter(p, i) for i, p in enumerate(raw))
    check_unique_keys([p.key for p in params], "study.optimize.parameters")
    # the study's own grid is replaced by one-value axes of the search's keys: the study parser
    # then checks robot, reference, constraints (over these keys), load case and fatigue settings
    axes = [{"key": p.key, "label": p.label, "unit": p.unit, "values": [p.choices[0] if p.categorical else p.low]}
            for p in params]
    study = parse_study({"study": {**{k: v for k, v in s.items() if k != "optimize"}, "parameters": axes}}, source)
    if study.multi_case:     # the search evaluates one run per trial (trial_task): not yet the study's mix
        raise UserError(f"flexrobot optimize: the study has {len(study.load_cases)} load_cases; the optimiser "
                        f"evaluates one load case (use `flexrobot study` for a duty cycle of several)")
    # default: the study's objectives (study.objectives, else J_m and J_osc)
    objectives = o.get("objectives", list(study.objectives))
    if not isinstance(objectives, list) or not 2 <= len(objectives) <= 3:
        raise UserError(f"study.optimize.objectives must list 2 or 3 criteria, got {objectives!r}")
    for name in objectives:
        if name not in OBJECTIVE_COLUMNS:
            raise UserError(f"study.optimize.objectives: unknown criterion {name!r} "
                            f"(known: {', '.join(OBJECTIVE_COLUMNS)})")
    if len({OBJECTIVE_COLUMNS[n] for n in objectives}) != len(objectives) or "J_m" not in objectives:
        raise UserError(f"study.optimize.objectives {objectives}: J_m once, then other criteria, none repeated")
    life = o.get("required_life_h", study.required_life_h)
    life = _finite(life, "study.optimize.required_life_h")
    if life < 0:      # 0: no requirement (every design whose lifetime was estimated meets it)
        raise UserError(f"study.optimize.required_life_h must be positive (or 0: none), got {life:g}")
    spec = OptimizeSpec(
        study=study, parameters=params, objectives=tuple(objectives), required_life_h=life,
        trials=_int(o.get("trials", DEFAULT_TRIALS), "study.optimize.trials", 1),
        seed=_int(o.get("seed", 0), "study.optimize.seed", 0),
        population=_int(o.get("population", DEFAULT_POPULATION), "study.optimize.population", 2),
        sampler=_sampler_name(o.get("sampler", DEFAULT_SAMPLER)), canonical={})
    canonical = {**study.canonical, "optimize": {
        "parameters": [[p.key, p.low, p.high, p.log, p.step, list(p.choices) if p.categorical else None]
                       for p in params],
        "objectives": list(objectives), "required_life_h": life, "population": spec.population,
        # the sampler only when not nsga2 (the first default): directories of before keep their hash
        **({"sampler": spec.sampler} if spec.sampler != "nsga2" else {})}}
    return OptimizeSpec(**{**spec.__dict__, "canonical": canonical})


def _sampler_name(value) -> str:
    if value not in SAMPLERS:
        raise UserError(f"study.optimize.sampler = {value!r} is not one of {', '.join(SAMPLERS)}")
    return str(value)


def load_optimize(path) -> OptimizeSpec:
    """Read a study file with an `optimize:` section."""
    p = Path(path)
    return parse_optimize(read_yaml(p, "study"), p.resolve())
