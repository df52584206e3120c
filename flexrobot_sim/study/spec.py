"""The design study file: parameter grid, constraints, reference configuration (paper sec. 3, 5.1).

A study varies robot parameters by dotted key (the same keys as ``flexrobot simulate --set``)
over a full-factorial grid. Configurations are numbered as in the paper's Fig. 3,
c = k1 + n1 k2 + n1 n2 k3 + ... + 1, the first axis varying fastest (for 6 x 6:
c = k1 + 6 k2 + 1). Constraints eliminate configurations before anything is simulated.

The load cases: ``study.load_cases`` (a list of {name, trajectory, share}, flexrobot_sim.load_case)
replaces the robot file's trajectory / load_cases; without it the robot file's ``load_cases`` (of
the reference configuration) are the study's.  With two or more cases every configuration runs
each of them (StudySpec.load_cases); a study of load_cases varies no trajectory or load_cases key.
"""

import copy
import hashlib
import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexrobot_common.errors import UserError
from flexrobot_common.paths import config_file
from flexrobot_common.yaml_file import read_yaml
from flexrobot_sim import criteria as _criteria
from flexrobot_sim.load_case import LoadCase, parse_load_cases
from flexrobot_sim.robot import DEFAULT_ROBOT, apply_override, key_under
from flexrobot_sim.study.expr import Expression, parse_expression

DEFAULT_STUDY = "study.yaml"
# Display units for report/figures only (values in files are SI): name -> factor from SI.
DISPLAY_UNITS = {"m": 1.0, "mm": 1e3, "cm": 1e2, "kg": 1.0, "g": 1e3, "rad": 1.0,
                 "deg": 180.0 / math.pi, "Pa": 1.0, "MPa": 1e-6, "GPa": 1e-9, "": 1.0}
_TOP_KEYS = {"name", "description", "robot", "set", "parameters", "reference", "constraints",
             "simulate", "fatigue", "optimize", "objectives", "load_cases"}   # optimize: read by flexrobot_sim.optimize.space
_AXIS_KEYS = {"key", "values", "linspace", "label", "unit"}
_SIM_KEYS = {"cycles", "rate_hz", "warmup_cycles", "settle_tol_m"}
# cycles simulated before those analysed: the first cycle starts from rest, the second still
# carries its decay; from the third on the damage per cycle of the default robot changes < 1 %
DEFAULT_WARMUP_CYCLES = 2
_FATIGUE_KEYS = {"required_life_h", "angles_deg", "haigh", "miner"}

Value = float | int | str | bool | tuple


@dataclass(frozen=True)
class Axis:
    """One study parameter: a robot dotted key and its grid values (SI)."""

    key: str
    values: tuple[Value, ...]
    label: str
    unit: str = ""

    def display(self, value: Value) -> str:
        """Human form of a value in the axis' display unit (e.g. 0.003 -> '3 mm')."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return str(value)
        scaled = value * DISPLAY_UNITS[self.unit]
        return f"{scaled:.6g} {self.unit}".rstrip()


@dataclass(frozen=True)
class Configuration:
    """A grid point: number c (1-based), grid indices k, parameter values, and the constraint
    that eliminates it (None when it is to be simulated)."""

    c: int
    k: tuple[int, ...]
    params: dict[str, Value]
    skipped_by: str | None = None


@dataclass(frozen=True)
class StudySpec:
    name: str
    description: str
    source: Path | None                      # the study file, None for a dict built in code
    robot_path: Path | None                  # None: the shipped default robot
    set: dict[str, Value]                    # overrides applied to every configuration
    axes: tuple[Axis, ...]
    reference: dict[str, Value]              # the initial configuration (m_0, load case)
    constraints: tuple[Expression, ...]
    cycles: int | None = None                # None: the robot file's trajectory.cycles
    rate_hz: float | None = None             # None: the robot file's simulation.rate_hz
    warmup_cycles: int = DEFAULT_WARMUP_CYCLES  # simulated before `cycles`, not analysed for fatigue
    required_life_h: float = 20000.0
    angles_deg: tuple[float, float, float] = (0.0, 180.0, 1.0)   # start, stop (exclusive), step
    haigh: str = "fkm"
    miner: str = "original"
    objectives: tuple[str, ...] = _criteria.DEFAULT_OBJECTIVES   # criteria.CRITERIA names, minimised
    settle_tol_m: float = _criteria.DEFAULT_SETTLE_TOL_M          # settling band of t_settle
    # the load cases (study file's, else the robot file's); two or more: every configuration runs each
    load_cases: tuple[LoadCase, ...] = ()
    canonical: dict = field(default_factory=dict, repr=False)

    @property
    def multi_case(self) -> bool:
        """Two or more load cases: runs/cNN/<case>.mcap, per-case columns, duty-cycle lifetime."""
        return len(self.load_cases) >= 2

    @property
    def keys(self) -> list[str]:
        return [a.key for a in self.axes]

    @property
    def size(self) -> int:
        return math.prod(len(a.values) for a in self.axes)

    def angles(self):
        """The cutting angles Phi in degrees (paper Algorithm 2)."""
        start, stop, step = self.angles_deg
        return np.arange(start, stop, step, dtype=float)

    def overrides(self, params: Mapping[str, Value]) -> dict[str, Value]:
        """Robot overrides of a configuration: the study's fixed set, then its parameters."""
        return {k: plain(v) for k, v in {**self.set, **params}.items()}

    def reference_overrides(self) -> dict[str, Value]:
        return {k: plain(v) for k, v in {**self.set, **self.reference}.items()}

    def spec_hash(self) -> str:
        """sha256 of the canonical study (and the robot file's bytes): --resume refuses another."""
        return hashlib.sha256(json.dumps(self.canonical, sort_keys=True).encode()).hexdigest()


def configuration_number(k: tuple[int, ...], sizes: tuple[int, ...]) -> int:
    """c = 1 + k1 + n1 k2 + n1 n2 k3 + ... (first axis fastest; paper: c = k1 + 6 k2 + 1)."""
    c, stride = 0, 1
    for ki, n in zip(k, sizes, strict=True):
        if not 0 <= ki < n:
            raise ValueError(f"grid index {ki} outside 0..{n - 1}")
        c += ki * stride
        stride *= n
    return c + 1


def configuration_indices(c: int, sizes: tuple[int, ...]) -> tuple[int, ...]:
    """Inverse of configuration_number."""
    rest = c - 1
    if not 0 <= rest < math.prod(sizes):
        raise ValueError(f"configuration {c} outside 1..{math.prod(sizes)}")
    k = []
    for n in sizes:
        k.append(rest % n)
        rest //= n
    return tuple(k)


def grid(spec: StudySpec) -> list[Configuration]:
    """Every configuration of the full-factorial grid in order of c, constraints applied."""
    sizes = tuple(len(a.values) for a in spec.axes)
    configs = []
    # itertools.product varies the last factor fastest: reverse so the first axis is fastest
    for rev_k in itertools.product(*(range(n) for n in reversed(sizes))):
        k = tuple(reversed(rev_k))
        params = {a.key: a.values[ki] for a, ki in zip(spec.axes, k, strict=True)}
        env = {**spec.set, **params}
        failed = next((e.text for e in spec.constraints if not _truth(e, env)), None)
        configs.append(Configuration(configuration_number(k, sizes), k, params, failed))
    return configs


def _truth(expr: Expression, env) -> bool:
    value = expr(env)
    if not isinstance(value, bool):
        raise UserError(f"constraint {expr.text!r} is not a comparison (it gives {value!r})")
    return value


def _value(v, where: str) -> Value:
    """A study value: number, string, bool, or a (nested) list of them, kept as a tuple."""
    if isinstance(v, bool | str):
        return v
    if isinstance(v, int | float):
        if not math.isfinite(v):
            raise UserError(f"{where}: value {v!r} is not finite")
        return v
    if isinstance(v, list | tuple) and v:
        return tuple(_value(x, where) for x in v)
    raise UserError(f"{where}: value {v!r} must be a number, a string or a list of numbers")


def plain(v):
    """A study value as the robot description wants it (tuples back to lists)."""
    return [plain(x) for x in v] if isinstance(v, tuple) else v


def _mapping(v, where: str) -> dict:
    if v is None:
        return {}
    if not isinstance(v, Mapping):
        raise UserError(f"{where} must be a mapping, got {type(v).__name__}")
    return dict(v)


def _unknown(d: Mapping, allowed: set[str], where: str) -> None:
    extra = sorted(set(d) - allowed)
    if extra:
        raise UserError(f"{where}: unknown key {extra[0]!r} (known: {', '.join(sorted(allowed))})")


def _number(v, where: str, *, positive: bool = False, integer: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise UserError(f"{where} must be a finite number, got {v!r}")
    if integer and int(v) != v:
        raise UserError(f"{where} must be an integer, got {v!r}")
    if positive and v <= 0:
        raise UserError(f"{where} must be positive, got {v!r}")
    return int(v) if integer else float(v)


def _warmup(v) -> int:
    n = _number(v, "study.simulate.warmup_cycles", integer=True)
    if n < 0:
        raise UserError(f"study.simulate.warmup_cycles must be 0 or more, got {v!r}")
    return n


def _objectives(raw) -> tuple[str, ...]:
    """study.objectives: two or more distinct criterion names (criteria.CRITERIA, aliases resolved)."""
    if raw is None:
        return _criteria.DEFAULT_OBJECTIVES
    if not isinstance(raw, list) or len(raw) < 2:
        raise UserError(f"study.objectives must be a list of at least two criteria such as "
                        f"{list(_criteria.DEFAULT_OBJECTIVES)}, got {raw!r}")
    names = tuple(_criteria.criterion(n, "study.objectives").name for n in raw)
    if len(set(names)) != len(names):
        raise UserError(f"study.objectives: criterion {next(n for n in names if names.count(n) > 1)!r} repeated")
    return names


def _axis(raw, i: int) -> Axis:
    where = f"study.parameters[{i}]"
    raw = _mapping(raw, where)
    _unknown(raw, _AXIS_KEYS, where)
    key = raw.get("key")
    if not isinstance(key, str) or not key.strip():
        raise UserError(f"{where}.key must be a robot dotted key such as links.1.section.t")
    where = f"study parameter {key!r}"
    if ("values" in raw) == ("linspace" in raw):
        raise UserError(f"{where}: give exactly one of 'values' or 'linspace'")
    if "linspace" in raw:
        ls = raw["linspace"]
        if not isinstance(ls, list) or len(ls) != 3:
            raise UserError(f"{where}: linspace must be [start, stop, count]")
        start, stop = (_number(x, f"{where} linspace") for x in ls[:2])
        count = _number(ls[2], f"{where} linspace count", integer=True)
        if count < 1:
            raise UserError(f"{where}: empty grid (linspace count {count})")
        values = tuple(start + (stop - start) * j / (count - 1) for j in range(count)) if count > 1 \
            else (start,)
    else:
        vals = raw["values"]
        if not isinstance(vals, list):
            raise UserError(f"{where}: values must be a list")
        if not vals:
            raise UserError(f"{where}: empty grid (no values)")
        values = tuple(_value(v, where) for v in vals)
        if len(set(values)) != len(values):
            raise UserError(f"{where}: repeated value in {list(values)}")
    unit = str(raw.get("unit", "") or "")
    if unit not in DISPLAY_UNITS:
        raise UserError(f"{where}: unknown display unit {unit!r} (known: {', '.join(DISPLAY_UNITS)})")
    return Axis(key=key, values=values, label=str(raw.get("label") or key), unit=unit)


def is_load_case_key(key: str) -> bool:
    """A dotted key that sets (part of) the load case: trajectory... or load_cases..."""
    return key_under(key, "trajectory", "load_cases")


def _robot_load_cases(robot_path: Path | None, overrides: dict) -> tuple[LoadCase, ...]:
    """The robot file's load_cases with the study's load-case overrides applied (not building, or
    failing on, the whole robot: validate_spec does that)."""
    p = robot_path if robot_path is not None else config_file(DEFAULT_ROBOT)
    raw = read_yaml(p, "robot")
    if not isinstance(raw, dict) or raw.get("load_cases") is None:
        return ()
    part = {"load_cases": copy.deepcopy(raw["load_cases"])}
    for key, value in overrides.items():
        if key_under(key, "load_cases"):
            apply_override(part, key, plain(value))
    if part["load_cases"] is None:
        return ()
    return parse_load_cases(part["load_cases"], "load_cases", base_dir=Path(p).parent)


def check_unique_keys(keys, where: str) -> None:
    """UserError naming the first dotted key given twice in a parameter list."""
    if len(set(keys)) != len(keys):
        raise UserError(f"{where}: parameter {next(k for k in keys if keys.count(k) > 1)!r} repeated")


def parse_study(data, source: Path | None = None) -> StudySpec:
    """A StudySpec from the parsed YAML document (top-level mapping ``study:``)."""
    if not isinstance(data, Mapping) or "study" not in data or len(data) != 1:
        raise UserError(f"{source or 'study'}: expected one top-level mapping 'study:'")
    s = _mapping(data["study"], "study")
    _unknown(s, _TOP_KEYS, "study")
    base = source.parent if source is not None else Path.cwd()
    robot_path = None
    if s.get("robot") is not None:
        robot_path = Path(str(s["robot"]))
        robot_path = robot_path if robot_path.is_absolute() else (base / robot_path)
        if not robot_path.is_file():
            raise UserError(f"study.robot: no such file {str(robot_path)!r}")
    fixed = {str(k): _value(v, f"study.set.{k}") for k, v in _mapping(s.get("set"), "study.set").items()}
    raw_axes = s.get("parameters")
    if not isinstance(raw_axes, list) or not raw_axes:
        raise UserError("study.parameters: empty grid (give at least one parameter with values)")
    axes = tuple(_axis(a, i) for i, a in enumerate(raw_axes))
    keys = [a.key for a in axes]
    check_unique_keys(keys, "study.parameters")
    reference = {str(k): _value(v, f"study.reference.{k}")
                 for k, v in _mapping(s.get("reference"), "study.reference").items()}
    raw_constraints = s.get("constraints") or []
    if not isinstance(raw_constraints, list):
        raise UserError("study.constraints must be a list of expressions")
    known = set(keys) | set(fixed)
    constraints = tuple(parse_expression(c, known) for c in raw_constraints)
    study_cases = () if s.get("load_cases") is None else parse_load_cases(s["load_cases"], "study.load_cases",
                                                                              base_dir=base)
    if study_cases:
        bad = next((k for k in [*fixed, *reference, *keys] if is_load_case_key(k)), None)
        if bad is not None:
            raise UserError(f"study.load_cases replaces the robot's load case, so {bad!r} cannot be set too "
                            f"(write it into the cases' trajectories)")
    load_cases = study_cases or _robot_load_cases(robot_path, {**fixed, **reference})
    if load_cases:
        bad = next((k for k in keys if is_load_case_key(k)), None)
        if bad is not None:
            raise UserError(f"study parameter {bad!r}: a study of load_cases cannot vary the load case (each "
                            f"case is planned once for the reference configuration)")
    sim = _mapping(s.get("simulate"), "study.simulate")
    _unknown(sim, _SIM_KEYS, "study.simulate")
    fat = _mapping(s.get("fatigue"), "study.fatigue")
    _unknown(fat, _FATIGUE_KEYS, "study.fatigue")
    angles = fat.get("angles_deg", [0.0, 180.0, 1.0])
    if not isinstance(angles, list) or len(angles) != 3:
        raise UserError("study.fatigue.angles_deg must be [start, stop, step] in degrees")
    angles = tuple(_number(a, "study.fatigue.angles_deg") for a in angles)
    if angles[2] <= 0 or angles[1] <= angles[0]:
        raise UserError(f"study.fatigue.angles_deg {list(angles)}: need stop > start and step > 0")
    spec_kwargs = dict(
        name=str(s.get("name") or (source.stem if source else "study")),
        description=str(s.get("description") or ""),
        source=source, robot_path=robot_path, set=fixed, axes=axes, reference=reference,
        constraints=constraints,
        cycles=None if sim.get("cycles") is None else
        _number(sim["cycles"], "study.simulate.cycles", positive=True, integer=True),
        rate_hz=None if sim.get("rate_hz") is None else
        _number(sim["rate_hz"], "study.simulate.rate_hz", positive=True),
        warmup_cycles=_warmup(sim.get("warmup_cycles", DEFAULT_WARMUP_CYCLES)),
        required_life_h=_number(fat.get("required_life_h", 20000.0), "study.fatigue.required_life_h",
                                positive=True),
        angles_deg=angles,
        haigh=str(fat.get("haigh", "fkm")), miner=str(fat.get("miner", "original")),
        objectives=_objectives(s.get("objectives")),
        settle_tol_m=_criteria.check_settle_tol(sim.get("settle_tol_m", _criteria.DEFAULT_SETTLE_TOL_M),
                                                "study.simulate.settle_tol_m"),
        load_cases=load_cases,
    )
    robot_file = robot_path if robot_path is not None else config_file("robot.yaml")
    robot_sha = hashlib.sha256(robot_file.read_bytes()).hexdigest() if robot_file.is_file() else None
    canonical = {
        k: v for k, v in spec_kwargs.items()
        if k not in ("source", "robot_path", "axes", "constraints", "description", "objectives", "settle_tol_m",
                     "load_cases")
    }
    if study_cases:         # the robot file's cases are in its hash; old studies have neither
        canonical["load_cases"] = [c.to_dict() for c in study_cases]
    # hashed only when not the default, so a study started before these keys existed still resumes
    if spec_kwargs["objectives"] != _criteria.DEFAULT_OBJECTIVES:
        canonical["objectives"] = list(spec_kwargs["objectives"])
    if spec_kwargs["settle_tol_m"] != _criteria.DEFAULT_SETTLE_TOL_M:
        canonical["settle_tol_m"] = spec_kwargs["settle_tol_m"]
    canonical.update(
        robot=str(robot_path) if robot_path else None, robot_sha256=robot_sha,
        axes=[[a.key, list(a.values)] for a in axes], constraints=[c.text for c in constraints],
        angles_deg=list(angles),
    )
    return StudySpec(**spec_kwargs, canonical=canonical)


def load_study(path: str | Path | None = None) -> StudySpec:
    """Read a study file (default: the shipped config/study.yaml)."""
    p = Path(path) if path is not None else config_file(DEFAULT_STUDY)
    data = read_yaml(p, "study")
    return parse_study(data, p.resolve())
