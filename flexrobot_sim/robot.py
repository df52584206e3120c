"""Robot description: YAML file -> validated `Robot` (joints, gearboxes, housings, elastic links,
payload, control gains, load-case trajectory, simulation settings).

Dotted-key overrides (API `load_robot(path, overrides)` and CLI `--set KEY=VALUE`) address any value
of the file; list entries are **1-based** (``links.1`` is the first elastic link, named link1 in
the results; ``joints.3`` the third joint), matching the names link1, link2 and the paper's t1, t2.
CLI values are parsed as YAML (``0.003``, ``true``, ``[0, 0, 1]``).  Every error names the key.

Conventions (SI): a joint sits at ``offset`` in the tip frame of the body before it (the world frame
for the first joint), turned by the fixed ``rpy`` (roll-pitch-yaw, R = Rz(y) Ry(p) Rx(r)), and
rotates about ``axis`` (joint frame).  Its housing (mass, COG, inertia about the COG, joint frame)
turns with q_A.  A link is clamped at ``offset`` in its joint's frame and runs along that frame's x
axis; the next joint sits at its deformed tip.  The payload and the end-effector point are given in
the last tip frame.  Gearbox values are referred to the output side (J_M on the motor shaft).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from flexrobot_common.errors import UserError
from flexrobot_common.paths import config_file
from flexrobot_common.yaml_file import dump_yaml, parse_yaml, read_yaml
from flexrobot_fatigue.material import get_material

from .dynamics import shape_functions
from .dynamics.gearbox import Gearbox
from .dynamics.section import make_section
from .load_case import DOUBLE_S, FILE, parse_load_cases, plan_trajectory, trajectory_kind
from .trajectory import _validate_waypoints

DEFAULT_ROBOT = "robot.yaml"

_TOP = {"name", "materials_file", "gravity", "joints", "links", "payload", "end_effector", "control",
        "trajectory", "load_cases", "simulation"}
_JOINT = {"name", "offset", "rpy", "axis", "gearbox", "housing", "control", "limits", "prescribed"}
_GEAR = {"ratio", "stiffness", "damping", "rotor_inertia", "torque_max"}
_BODY = {"mass", "cog", "inertia"}
_JCTRL = {"kp", "kd"}
_LIMITS = {"q_min", "q_max", "v_max"}
_LINK = {"name", "joint", "length", "offset", "material", "section", "shape_functions"}
_SHAPES = {"kind", "v", "w", "theta"}
_CTRL = {"gravity_compensation"}
_SIM = {"rate_hz", "substeps", "shape_functions", "quadrature_points", "geometric_stiffening",
        "structural_damping", "rotary_inertia", "rho_inf", "newton_tol", "max_newton", "static_start",
        "dynamics"}
DYNAMICS = ("auto", "direct", "recursive")

# Physical plausibility bounds (README "What is checked before anything runs"): beyond them a value
# is a typo or a unit slip, and the dynamics overflow or lose all significant digits.
LINK_LENGTH_MAX_M = 100.0       # longer than any serial robot arm (and than the Euler-Bernoulli scope)
MASS_MAX_KG = 1.0e5             # payload / housing: 100 t, beyond any robot's payload
INERTIA_MAX_KGM2 = MASS_MAX_KG * 10.0**2    # 100 t at 10 m
GEAR_RATIO_MAX = 1.0e5          # multi-stage gearheads reach a few thousand
GEAR_STIFFNESS_MAX_NM_RAD = 1.0e12   # large industrial gears are ~1e7; 1e9 already acts rigid
GEAR_DAMPING_MAX_NMS_RAD = 1.0e9
ROTOR_INERTIA_RANGE_KGM2 = (1.0e-10, 1.0e3)   # a micromotor's rotor .. a ship's turbine
SUBSTEPS_MAX = 1000             # more: raise simulation.rate_hz instead (the step is 1 / (rate x substeps))
KP_MAX_PER_GEAR_STIFFNESS = 1.0e6   # kp / c: the motor is locked anyway; beyond, digits are lost
PD_DAMPING_RATIO_MAX = 1.0e3        # kd / (2 sqrt((kp + c) J_M i^2)): a motor that never moves
# monomials (xi/L)^k make a Hilbert-like mass matrix: from 10 per direction it is singular in double
# precision (the clamped-link eigenproblem fails); the orthogonal eigenfunctions are fine up to 12
SHAPE_FUNCTIONS_MAX = {"poly": 8, "eigen": 12}
RATE_MAX_HZ = 1.0e6             # a 1 us step resolves 100 kHz, far above any structural mode of an arm


# ----------------------------------------------------------------------------- described parts
@dataclass(frozen=True)
class RigidBody:
    mass_kg: float
    cog_m: np.ndarray             # (3,) in the carrying frame
    inertia_kgm2: np.ndarray      # (3, 3) about the COG, carrying frame


@dataclass(frozen=True)
class Joint:
    name: str
    offset_m: np.ndarray
    rotation: np.ndarray          # (3, 3) fixed rotation previous tip frame -> joint frame
    axis: np.ndarray              # (3,) unit, joint frame
    gearbox: Gearbox
    housing: RigidBody
    kp_nm_rad: float
    kd_nms_rad: float
    q_min_rad: float
    q_max_rad: float
    v_max_rad_s: float
    prescribed: bool              # driven kinematically: q_A = q_M = q_d(t)


@dataclass(frozen=True)
class ShapeSpec:
    kind: str
    n_v: int
    n_w: int
    n_t: int


@dataclass(frozen=True)
class Link:
    name: str
    joint: int                    # 0-based index of the carrying joint
    length_m: float
    offset_m: np.ndarray
    material: object              # flexrobot_fatigue.material.Material
    section: object               # flexrobot_sim.dynamics.section.Section
    shapes: ShapeSpec

    @property
    def mass_kg(self) -> float:
        return self.material.density_kg_m3 * self.section.area_m2 * self.length_m


@dataclass(frozen=True)
class SimSettings:
    rate_hz: float
    substeps: int
    quadrature_points: int | None
    geometric_stiffening: bool
    structural_damping: float     # damping ratio at each link's first clamped bending mode
    rotary_inertia: bool
    rho_inf: float                # generalized-alpha spectral radius at infinity
    newton_tol: float
    max_newton: int
    static_start: bool            # start from the static equilibrium at q_d(0)
    dynamics: str = "auto"        # forward dynamics: direct M(q) form, O(n) recursion, or auto


@dataclass(frozen=True)
class Robot:
    name: str
    gravity_m_s2: np.ndarray
    joints: tuple[Joint, ...]
    links: tuple[Link, ...]
    payload: RigidBody
    ee_offset_m: np.ndarray
    gravity_compensation: bool
    trajectory_spec: dict
    sim: SimSettings
    spec: dict = field(repr=False)          # the effective description (after overrides)
    load_cases: tuple = ()                  # load_case.LoadCase of `load_cases:`; trajectory_spec = the first's

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def mass_kg(self) -> float:
        """Moved mass m(p) (J_m of the design study): the arm the drives accelerate, i.e. every
        elastic link plus the housings of the joints downstream of the first elastic link (those
        carried by the links, e.g. the elbow unit).  Not counted: the payload (it belongs to the
        task) and the housings up to and including the first link's joint (base turret, shoulder
        unit), which turn about fixed axes and are the same in every design."""
        if not self.links:
            return float(sum(j.housing.mass_kg for j in self.joints))
        first = self.links[0].joint
        return float(sum(lk.mass_kg for lk in self.links)
                     + sum(j.housing.mass_kg for j in self.joints[first + 1:]))

    def trajectory(self, cycles: int | None = None):
        """The representative load case q_d(t) of trajectory.kind (flexrobot_sim.load_case)."""
        return plan_trajectory(self, self.trajectory_spec, cycles=cycles, where="trajectory")

    def to_yaml(self) -> str:
        return dump_yaml(self.spec, sort_keys=False, default_flow_style=None)


# ----------------------------------------------------------------------------- value checks
def _is_num(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | float)


def _num(spec: dict, key: str, where: str, *, default=None, positive=False, nonneg=False, finite=True,
         maximum=None, why=""):
    if key not in spec or spec[key] is None:
        if default is None:
            raise UserError(f"{where}.{key} is missing")
        return float(default)
    v = spec[key]
    if isinstance(v, str):
        try:
            v = float(v)           # YAML 1.1 reads 1e5 (no dot) as a string
        except ValueError:
            raise UserError(f"{where}.{key} = {spec[key]!r} is not a number") from None
    if not _is_num(v):
        raise UserError(f"{where}.{key} = {v!r} is not a number")
    v = float(v)
    if finite and not math.isfinite(v):
        raise UserError(f"{where}.{key} = {v!r} must be finite")
    if positive and not v > 0:
        raise UserError(f"{where}.{key} = {v!r} must be > 0")
    if nonneg and not v >= 0:
        raise UserError(f"{where}.{key} = {v!r} must be >= 0")
    if maximum is not None and v > maximum:
        raise UserError(f"{where}.{key} = {v:g} is beyond the plausible maximum {maximum:g}{why}")
    return v


def _int(spec, key, where, *, default, minimum=1):
    v = spec.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise UserError(f"{where}.{key} = {v!r} must be an integer >= {minimum}")
    return v


def _bool(spec, key, where, *, default):
    v = spec.get(key, default)
    if not isinstance(v, bool):
        raise UserError(f"{where}.{key} = {v!r} must be true or false")
    return v


def _vec3(spec, key, where, *, default=None, unit=False):
    v = spec.get(key, default)
    if v is None:
        raise UserError(f"{where}.{key} is missing")
    try:
        arr = np.array([float(x) for x in v], dtype=float) if isinstance(v, list | tuple) else None
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise UserError(f"{where}.{key} = {v!r} must be a list of 3 finite numbers")
    if unit:
        n = float(np.linalg.norm(arr))
        if n == 0:
            raise UserError(f"{where}.{key} = {v!r} must not be the zero vector")
        arr = arr / n
    return arr


def _inertia(spec, key, where):
    v = spec.get(key, [0.0, 0.0, 0.0])
    try:
        arr = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise UserError(f"{where}.{key} = {v!r} must be 3 principal values or a 3x3 matrix (kg m^2)") from None
    if arr.shape == (3,):
        arr = np.diag(arr)
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise UserError(f"{where}.{key} = {v!r} must be 3 principal values or a 3x3 matrix (kg m^2)")
    if not np.allclose(arr, arr.T) or np.linalg.eigvalsh(arr).min() < -1e-12 * max(1.0, abs(arr).max()):
        raise UserError(f"{where}.{key} must be symmetric positive semi-definite")
    if abs(arr).max() > INERTIA_MAX_KGM2:
        raise UserError(f"{where}.{key} = {abs(arr).max():g} kg m^2 is beyond the plausible maximum "
                        f"{INERTIA_MAX_KGM2:g} kg m^2 (100 t at 10 m: a typo or a unit slip?)")
    return arr


def _check_keys(spec, allowed, where):
    if not isinstance(spec, dict):
        raise UserError(f"{where} must be a mapping")
    for key in spec:
        if key not in allowed:
            raise UserError(f"{where}.{key} is not a known key (allowed: {', '.join(sorted(allowed))})")


def _rpy(rpy):
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


# ----------------------------------------------------------------------------- parsing
def _body(spec, where) -> RigidBody:
    _check_keys(spec, _BODY, where)
    return RigidBody(mass_kg=_num(spec, "mass", where, nonneg=True, maximum=MASS_MAX_KG,
                                  why=" kg (100 t: a typo or a unit slip?)"),
                     cog_m=_vec3(spec, "cog", where, default=[0.0, 0.0, 0.0]),
                     inertia_kgm2=_inertia(spec, "inertia", where))


def _shapes(spec, where, default: ShapeSpec | None) -> ShapeSpec:
    _check_keys(spec, _SHAPES, where)
    d = default or ShapeSpec("poly", 3, 3, 2)
    kind = spec.get("kind", d.kind)
    if kind not in shape_functions.KINDS:
        raise UserError(f"{where}.kind = {kind!r} is not one of {', '.join(shape_functions.KINDS)}")
    n = [_int(spec, k, where, default=dv, minimum=0) for k, dv in (("v", d.n_v), ("w", d.n_w), ("theta", d.n_t))]
    limit = SHAPE_FUNCTIONS_MAX[kind]
    if max(n) > limit:
        raise UserError(f"{where}: at most {limit} shape functions per direction with kind {kind} (got "
                        f"{max(n)})" + ("; kind: eigen takes up to 12" if kind == "poly" else ""))
    return ShapeSpec(kind, *n)


def _joint(spec, i, n_links_hint) -> Joint:
    where = f"joints.{i + 1}"
    _check_keys(spec, _JOINT, where)
    name = spec.get("name", f"joint{i + 1}")
    if not isinstance(name, str) or not name:
        raise UserError(f"{where}.name = {name!r} must be a non-empty string")
    g = spec.get("gearbox")
    if g is None:
        raise UserError(f"{where}.gearbox is missing")
    _check_keys(g, _GEAR, f"{where}.gearbox")
    gw = f"{where}.gearbox"
    jm = _num(g, "rotor_inertia", gw, positive=True, maximum=ROTOR_INERTIA_RANGE_KGM2[1], why=" kg m^2")
    if jm < ROTOR_INERTIA_RANGE_KGM2[0]:
        raise UserError(f"{gw}.rotor_inertia = {jm:g} kg m^2 is below the plausible minimum "
                        f"{ROTOR_INERTIA_RANGE_KGM2[0]:g} kg m^2 (a typo or a unit slip?)")
    gear = Gearbox(ratio=_num(g, "ratio", gw, positive=True, maximum=GEAR_RATIO_MAX),
                   stiffness_nm_rad=_num(g, "stiffness", gw, positive=True, maximum=GEAR_STIFFNESS_MAX_NM_RAD,
                                         why=" N m/rad (1e9 already acts rigid)"),
                   damping_nms_rad=_num(g, "damping", gw, nonneg=True, maximum=GEAR_DAMPING_MAX_NMS_RAD,
                                        why=" N m s/rad"),
                   rotor_inertia_kgm2=jm,
                   torque_max_nm=_num(g, "torque_max", gw, positive=True))
    ctrl = spec.get("control", {})
    _check_keys(ctrl, _JCTRL, f"{where}.control")
    lim = spec.get("limits", {})
    _check_keys(lim, _LIMITS, f"{where}.limits")
    kp = _num(ctrl, "kp", f"{where}.control", nonneg=True, default=0.0)
    kd = _num(ctrl, "kd", f"{where}.control", nonneg=True, default=0.0)
    _check_gains(kp, kd, gear, where)
    q_min = _num(lim, "q_min", f"{where}.limits", default=-math.pi)
    q_max = _num(lim, "q_max", f"{where}.limits", default=math.pi)
    if not q_max > q_min:
        raise UserError(f"{where}.limits.q_max = {q_max} must be above q_min = {q_min}")
    return Joint(name=name, offset_m=_vec3(spec, "offset", where, default=[0.0, 0.0, 0.0]),
                 rotation=_rpy(_vec3(spec, "rpy", where, default=[0.0, 0.0, 0.0])),
                 axis=_vec3(spec, "axis", where, unit=True), gearbox=gear,
                 housing=_body(spec.get("housing", {"mass": 0.0}), f"{where}.housing"),
                 kp_nm_rad=kp, kd_nms_rad=kd,
                 q_min_rad=q_min, q_max_rad=q_max,
                 v_max_rad_s=_num(lim, "v_max", f"{where}.limits", positive=True, default=math.inf, finite=False),
                 prescribed=_bool(spec, "prescribed", where, default=False))


def _check_gains(kp: float, kd: float, gear: Gearbox, where: str) -> None:
    """Refuse PD gains no drive has.  The generalized-alpha scheme is unconditionally stable for the
    linear PD + gear loop (Chung & Hulbert 1993), so the step sets no bound; kp far above the gear
    stiffness c only locks the motor harder (J_osc unchanged from kp = 1e7 to 1e10 N m/rad on the
    default elbow) while round-off grows with kp / c: the static start fails from kp / c ~ 2e7.
    kd is bounded by the damping ratio of the motor on kp + c: far above it the motor creeps."""
    c = gear.stiffness_nm_rad
    if kp > KP_MAX_PER_GEAR_STIFFNESS * c:
        raise UserError(f"{where}.control.kp = {kp:g} N m/rad is above {KP_MAX_PER_GEAR_STIFFNESS:g} x the gear "
                        f"stiffness {where}.gearbox.stiffness = {c:g} N m/rad (bound {KP_MAX_PER_GEAR_STIFFNESS * c:g}):"
                        f" the motor is locked long before, and the simulation loses its significant digits")
    zeta = kd / (2.0 * math.sqrt((kp + c) * gear.reflected_inertia_kgm2))
    if zeta > PD_DAMPING_RATIO_MAX:
        kd_max = PD_DAMPING_RATIO_MAX * 2.0 * math.sqrt((kp + c) * gear.reflected_inertia_kgm2)
        raise UserError(f"{where}.control.kd = {kd:g} N m s/rad gives the motor a damping ratio of {zeta:.3g} "
                        f"on kp + gear stiffness (bound {PD_DAMPING_RATIO_MAX:g}, i.e. kd <= {kd_max:.3g} N m s/rad):"
                        f" the motor would barely move")


def _link(spec, i, joints, default_shapes, materials_file) -> Link:
    where = f"links.{i + 1}"
    _check_keys(spec, _LINK, where)
    jref = spec.get("joint")
    names = [j.name for j in joints]
    if isinstance(jref, str) and jref in names:
        j = names.index(jref)
    elif _is_num(jref) and int(jref) == jref and 1 <= int(jref) <= len(joints):
        j = int(jref) - 1
    else:
        raise UserError(f"{where}.joint = {jref!r} must name a joint ({', '.join(names)}) or be its 1-based index")
    if "material" not in spec or not isinstance(spec["material"], str):
        raise UserError(f"{where}.material is missing (a name from the materials file)")
    try:
        material = get_material(spec["material"], materials_file)
    except UserError as exc:
        raise UserError(f"{where}.material: {exc}") from None
    if "section" not in spec:
        raise UserError(f"{where}.section is missing")
    section = make_section(spec["section"], where=f"{where}.section")
    length = _num(spec, "length", where, positive=True, maximum=LINK_LENGTH_MAX_M,
                  why=" m (a typo or a unit slip? lengths are in m)")
    return Link(name=f"link{i + 1}", joint=j, length_m=length,
                offset_m=_vec3(spec, "offset", where, default=[0.0, 0.0, 0.0]), material=material,
                section=section,
                shapes=_shapes(spec.get("shape_functions", {}), f"{where}.shape_functions", default_shapes))


def _substeps(spec, where) -> int:
    n = _int(spec, "substeps", where, default=1)
    if n > SUBSTEPS_MAX:
        raise UserError(f"{where}.substeps = {n} is above {SUBSTEPS_MAX}: raise simulation.rate_hz instead "
                        f"(the step is 1 / (rate_hz x substeps))")
    return n


def _sim(spec) -> tuple[SimSettings, ShapeSpec]:
    where = "simulation"
    _check_keys(spec, _SIM, where)
    shapes = _shapes(spec.get("shape_functions", {}), f"{where}.shape_functions", None)
    nq = spec.get("quadrature_points")
    if nq is not None:
        nq = _int(spec, "quadrature_points", where, default=None, minimum=1)
    dyn = spec.get("dynamics", "auto")
    if dyn not in DYNAMICS:
        raise UserError(f"{where}.dynamics = {dyn!r} is not one of {', '.join(DYNAMICS)}")
    rho = _num(spec, "rho_inf", where, default=0.8)
    if not 0.0 <= rho <= 1.0:
        raise UserError(f"{where}.rho_inf = {rho} must be in [0, 1]")
    return SimSettings(rate_hz=_num(spec, "rate_hz", where, positive=True, default=1000.0, maximum=RATE_MAX_HZ,
                                    why=" Hz (a 1 us step resolves 100 kHz, far above the arm's modes)"),
                       substeps=_substeps(spec, where),
                       quadrature_points=nq,
                       geometric_stiffening=_bool(spec, "geometric_stiffening", where, default=True),
                       structural_damping=_num(spec, "structural_damping", where, nonneg=True, default=0.0,
                                               maximum=1.0, why=" (a damping ratio: 1 is critical)"),
                       rotary_inertia=_bool(spec, "rotary_inertia", where, default=False),
                       rho_inf=rho, newton_tol=_num(spec, "newton_tol", where, positive=True, default=1e-8),
                       max_newton=_int(spec, "max_newton", where, default=12),
                       static_start=_bool(spec, "static_start", where, default=True),
                       dynamics=dyn), shapes


def parse_robot(spec: dict, base_dir: Path | None = None) -> Robot:
    """Validate a robot mapping (the YAML document) and build the Robot."""
    _check_keys(spec, _TOP, "robot")
    mfile = spec.get("materials_file")
    if mfile is not None:
        if not isinstance(mfile, str):
            raise UserError(f"materials_file = {mfile!r} must be a path")
        p = Path(mfile)
        mfile = str(p if p.is_absolute() or base_dir is None else base_dir / p)
    sim, shapes = _sim(spec.get("simulation", {}) or {})
    js = spec.get("joints")
    if not isinstance(js, list) or not js:
        raise UserError("joints must be a non-empty list of joints")
    joints = tuple(_joint(j, i, 0) for i, j in enumerate(js))
    if len(set(j.name for j in joints)) != len(joints):
        raise UserError("joints: names must be unique")
    ls = spec.get("links", [])
    if not isinstance(ls, list):
        raise UserError("links must be a list of elastic links")
    if not ls:
        # the method rates the roots of elastic links: a rigid robot has no stress to rate
        raise UserError("links is empty: at least one elastic link is required (the stresses and the "
                        "fatigue lifetime are those of the elastic links' roots)")
    links = tuple(_link(lk, i, joints, shapes, mfile) for i, lk in enumerate(ls))
    carried = [lk.joint for lk in links]
    if len(set(carried)) != len(carried):
        raise UserError("links: each joint carries at most one elastic link")
    if carried != sorted(carried):
        raise UserError("links must be listed in chain order (links.1 nearest the base)")
    payload = _body(spec.get("payload", {"mass": 0.0}), "payload")
    ee = spec.get("end_effector", {})
    _check_keys(ee, {"offset"}, "end_effector")
    ctrl = spec.get("control", {})
    _check_keys(ctrl, _CTRL, "control")
    traj = spec.get("trajectory")
    cases = () if spec.get("load_cases") is None else parse_load_cases(spec["load_cases"])
    if cases:
        if traj is not None:        # which one would be meant is a guess: refuse
            raise UserError("robot: give either trajectory: (one load case) or load_cases: (several, with "
                            "shares), not both")
        traj = cases[0].trajectory
    if not isinstance(traj, dict):
        raise UserError("trajectory is missing (waypoints, v_max, a_max, j_max, dwell, cycles)")
    robot = Robot(name=str(spec.get("name", "robot")), gravity_m_s2=_vec3(spec, "gravity", "robot",
                                                                            default=[0.0, 0.0, -9.81]),
                  joints=joints, links=links, payload=payload,
                  ee_offset_m=_vec3(ee, "offset", "end_effector", default=[0.0, 0.0, 0.0]),
                  gravity_compensation=_bool(ctrl, "gravity_compensation", "control", default=False),
                  trajectory_spec=traj, sim=sim, spec=spec, load_cases=cases)
    if not cases:
        _check_trajectory(robot)
    for i, case in enumerate(cases, start=1):
        try:
            _check_trajectory(dataclasses.replace(robot, trajectory_spec=case.trajectory))
        except UserError as exc:
            raise UserError(f"load_cases.{i} ({case.name}): {exc}") from None
    return robot


def _check_trajectory(robot: Robot) -> None:
    """Plan the load case once: bad trajectory keys, waypoints of the wrong width or outside the
    joint limits and velocity limits above the joints' limits raise UserError naming the key."""
    nj = len(robot.joints)
    kind = trajectory_kind(robot.trajectory_spec)
    if kind == FILE:
        robot.trajectory()          # reads the file and checks it against the joint limits
        return
    # the waypoints' width first: planning would blame the per-joint limits for a short waypoint
    wp = robot.trajectory_spec.get("waypoints")
    wp = _validate_waypoints(wp, "trajectory") if wp is not None else None
    if wp is not None and wp.shape[1] != nj:
        raise UserError(f"trajectory.waypoints have {wp.shape[1]} joint values each, the robot has {nj} "
                        f"joints ({', '.join(robot.joint_names)})")
    if kind != DOUBLE_S:            # time_optimal: planned when used (toppra), bounded by the joint limits
        waypoints = _validate_waypoints(robot.trajectory_spec.get("waypoints"), "trajectory")
    else:
        traj = robot.trajectory()
        waypoints = traj.waypoints_rad
    for k, wp in enumerate(waypoints):
        for i, j in enumerate(robot.joints):
            if not j.q_min_rad <= wp[i] <= j.q_max_rad:
                raise UserError(f"trajectory.waypoints.{k + 1}: {j.name} = {wp[i]:g} rad is outside "
                                f"joints.{i + 1}.limits [{j.q_min_rad:g}, {j.q_max_rad:g}] rad")
    if kind != DOUBLE_S:
        return
    peak_v = traj.peaks()["velocity"]
    for i, j in enumerate(robot.joints):
        if peak_v[i] > j.v_max_rad_s * (1 + 1e-9):
            raise UserError(f"trajectory.v_max: {j.name} velocity {peak_v[i]:g} rad/s exceeds "
                            f"joints.{i + 1}.limits.v_max = {j.v_max_rad_s:g} rad/s")


# ----------------------------------------------------------------------------- overrides
def parse_override(text: str) -> tuple[str, object]:
    """'KEY=VALUE' -> (key, YAML-parsed value)."""
    if "=" not in text:
        raise UserError(f"--set {text!r} must be KEY=VALUE (e.g. links.1.section.t=0.003)")
    key, _, raw = text.partition("=")
    key = key.strip()
    if not key:
        raise UserError(f"--set {text!r} has an empty key")
    try:
        value = parse_yaml(raw)
    except yaml.YAMLError:
        raise UserError(f"--set {key}: value {raw!r} is not valid YAML") from None
    return key, value


def key_under(key: str, *roots: str) -> bool:
    """Whether the dotted key is one of `roots` or a key below one ('trajectory.v_max' is under 'trajectory')."""
    return any(key == root or key.startswith(root + ".") for root in roots)


def apply_override(spec: dict, key: str, value) -> None:
    """Set the dotted key (list segments 1-based) in spec, in place; UserError naming the key."""
    parts = key.split(".")
    node = spec
    for n, part in enumerate(parts):
        last = n == len(parts) - 1
        here = ".".join(parts[:n + 1])
        if isinstance(node, list):
            if not part.isdigit() or not 1 <= int(part) <= len(node):
                raise UserError(f"unknown key {key!r}: {here!r} is not an entry 1..{len(node)} of the list")
            idx = int(part) - 1
            if last:
                node[idx] = value
            else:
                node = node[idx]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                if part not in node or node[part] is None:
                    node[part] = {}
                node = node[part]
        else:
            raise UserError(f"unknown key {key!r}: {'.'.join(parts[:n])!r} is a value, not a mapping or list")


def _normalise_overrides(overrides) -> list[tuple[str, object]]:
    if isinstance(overrides, dict):
        return [(str(k), v) for k, v in overrides.items()]
    out = []
    for item in overrides or ():
        if isinstance(item, str):
            out.append(parse_override(item))
        else:
            k, v = item
            out.append((str(k), v))
    return out


def load_robot(path: str | None = None, overrides: dict | list[str] = ()) -> Robot:
    """Read a robot YAML (default: the shipped config/robot.yaml), apply dotted-key overrides
    (dict key -> value or 'KEY=VALUE' strings, list indices 1-based) and validate."""
    p = Path(path) if path is not None else config_file(DEFAULT_ROBOT)
    spec = read_yaml(p, "robot")
    if not isinstance(spec, dict):
        raise UserError(f"robot file {str(p)!r} must hold a mapping (name, joints, links, ...)")
    spec = copy.deepcopy(spec)
    traj = spec.get("trajectory")
    if isinstance(traj, dict) and traj.get("kind") == FILE and isinstance(traj.get("path"), str):
        # the file's trajectory path is relative to the robot file (like materials_file); one given
        # by --set is relative to the current directory, so this happens before the overrides
        traj["path"] = str(p.parent / traj["path"]) if not Path(traj["path"]).is_absolute() else traj["path"]
    cases = spec.get("load_cases")
    for case in cases if isinstance(cases, list) else ():     # the same for each load case's file
        traj = case.get("trajectory") if isinstance(case, dict) else None
        if isinstance(traj, dict) and traj.get("kind") == FILE and isinstance(traj.get("path"), str) \
                and not Path(traj["path"]).is_absolute():
            traj["path"] = str(p.parent / traj["path"])
    for key, value in _normalise_overrides(overrides):
        apply_override(spec, key, value)
    return parse_robot(spec, base_dir=p.parent)
