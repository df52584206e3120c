"""URDF in and out: our robot description <-> the URDF of its rigid kinematic chain.

Export (`export_urdf`): one URDF link per joint body, in the joint frame (our joint frame is the URDF
child frame: origin = our offset and rpy in the frame before, then the rotation about the axis):

    world -[joint 1]-> <body 1> -[joint 2]-> ... -> <last frame> -[payload_fixed]-> payload -[tool0_fixed]-> tool0

A body is ``linkK`` when its joint carries the elastic link K (the housing and the tube, lumped into
one inertial), otherwise ``<joint name>_link`` (the housing).  The tube's rigid tip frame is the
massless ``linkK_tip`` (fixed joint ``linkK_tip_fixed`` at offset + L x); the next joint or the payload
hangs from it.  ``payload`` carries the payload's inertial at the last tip frame, ``tool0`` is the
end-effector point.  Inertials are the rigid-body values: the housing's (mass, COG, inertia about the
COG) and the tube's as a prismatic thin-walled solid of the section (mass rho A L at L/2,
I_xx = rho L (I_y + I_z), I_yy = rho L I_y + m L^2 / 12, I_zz = rho L I_z + m L^2 / 12).  URDF has no
elastic links, gear springs, motors or controllers: what it cannot carry (gearboxes, PD gains,
sections, materials, the link's offset and length, gravity, trajectory, simulation settings) goes
into one ``<flexrobot:extension>`` element (namespace EXTENSION_NS, a YAML document in the robot
file's schema), which URDF parsers ignore.

Import (`import_urdf`): a serial chain of revolute/continuous and fixed joints from the root link.
Fixed-joint children are lumped (parallel-axis theorem) into the body they hang from; those after
the last joint body are the payload, the leaf frame is the end-effector point.  An elastic link
(named with its sections: `ElasticSpec`) runs from its joint frame's origin to the origin of its
child joint (the tip): the joint frame is turned (least rotation) so that its x axis points there,
and the link's <inertial> is taken as housing + tube (the tube is subtracted, the rest is the
housing).  With the extension, its values are used (offsets and lengths exactly, no turning); the
options override it.  The URDF is read with the standard library's XML parser and every value used
is checked (an absent inertia entry is an error, not a default).
"""

from __future__ import annotations

import copy
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from flexrobot_common.errors import UserError
from flexrobot_common.paths import config_file
from flexrobot_common.yaml_file import dump_yaml, parse_yaml, read_yaml
from flexrobot_fatigue.material import get_material

from .dynamics.section import make_section
from .robot import DEFAULT_ROBOT, Robot, parse_robot

EXTENSION_NS = "urn:flexrobot:urdf-extension:1"
EXTENSION_TAG = f"{{{EXTENSION_NS}}}extension"
EXTENSION_FORMAT = 1
ROOT_LINK = "world"
PAYLOAD_LINK = "payload"
TOOL_LINK = "tool0"                     # the ROS-Industrial name of the end-effector frame
# URDF needs a finite velocity limit: a joint without one is written with this (the extension
# carries the exact "no limit")
UNLIMITED_VELOCITY_RAD_S = 1.0e6
# simple visuals: solids of this density give the housing cylinders and payload spheres their size
VISUAL_DENSITY_KG_M3 = 2700.0
HOUSING_RGBA = "0.35 0.37 0.42 1"
TUBE_RGBA = "0.78 0.80 0.84 1"
PAYLOAD_RGBA = "0.85 0.45 0.15 1"

# Defaults of `import_urdf` for what a plain URDF does not carry (README "URDF"): a mid-size
# harmonic-drive-like gear and a plain motor-side PD loop (the shipped robot's elbow values, the
# shoulder's gear stiffness and a damping between theirs).
JOINT_DEFAULTS = {
    "ratio": 100.0,              # i_G
    "stiffness": 1.0e4,          # c, N m/rad
    "damping": 10.0,             # d, N m s/rad
    "rotor_inertia": 3.0e-5,     # J_M, kg m^2 (motor shaft): J_M i_G^2 = 0.3 kg m^2
    "torque_max": 150.0,         # N m, output side (used when the URDF joint has no effort limit)
    "kp": 3000.0,                # N m/rad
    "kd": 150.0,                 # N m s/rad
}
GEAR_KEYS = ("ratio", "stiffness", "damping", "rotor_inertia", "torque_max")
DEFAULT_MATERIAL = "EN AW-6082 T6"
# the sizes of each profile in the order of an --elastic spec (make_section's keys)
PROFILE_SIZES = {"hollow_square": ("a", "t"), "hollow_rectangle": ("b", "h", "t"), "hollow_circle": ("d", "t")}
_PROFILE_FORMS = ", ".join(":".join((p, *sizes)) for p, sizes in PROFILE_SIZES.items())
# placeholder load case of a plain import (README "URDF"): every joint from 0 by +0.5 rad
PLACEHOLDER_STEP_RAD = 0.5
PLACEHOLDER_LIMITS = {"v_max": 1.0, "a_max": 5.0, "j_max": 50.0, "dwell": 0.5, "cycles": 1}
_TIDY_DIGITS = 12                # derived values (sums, differences, rotations) are rounded to this
_ZERO_ABS = 1e-12                # m, rad: below this a derived offset or angle is zero
_ZERO_REL = 1e-12                # mass, inertia: below this fraction of the body's they are zero


# ----------------------------------------------------------------------------- rigid-body helpers
def rpy_matrix(rpy) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the URDF (and robot.py) convention."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def matrix_rpy(R) -> np.ndarray:
    """Roll, pitch, yaw of a rotation matrix (inverse of rpy_matrix; roll = 0 at gimbal lock)."""
    R = np.asarray(R, float)
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:
        return np.array([0.0, pitch, math.atan2(-R[0, 1], R[1, 1])])
    return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])


def transform(R, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def inverse(T) -> np.ndarray:
    R, p = T[:3, :3], T[:3, 3]
    return transform(R.T, -R.T @ p)


def rotation_x_to(direction) -> np.ndarray:
    """The least rotation Q with Q e_x = direction / |direction| (Rodrigues)."""
    n = np.asarray(direction, float) / np.linalg.norm(direction)
    x = np.array([1.0, 0.0, 0.0])
    v = np.cross(x, n)
    s, c = float(np.linalg.norm(v)), float(x @ n)
    if s == 0.0:
        return np.eye(3) if c > 0 else np.diag([-1.0, -1.0, 1.0])    # half turn about z
    k = v / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


@dataclass(frozen=True)
class Body:
    """A rigid body in some frame: mass, COG and inertia about the COG (kg, m, kg m^2)."""

    mass_kg: float
    cog_m: np.ndarray
    inertia_kgm2: np.ndarray

    def moved(self, T) -> Body:
        """The body expressed in the frame in which T places its current frame."""
        R = T[:3, :3]
        return Body(self.mass_kg, R @ self.cog_m + T[:3, 3], R @ self.inertia_kgm2 @ R.T)

    def origin_inertia(self) -> np.ndarray:
        """Inertia about the frame origin (Steiner)."""
        c = self.cog_m
        return self.inertia_kgm2 + self.mass_kg * (c @ c * np.eye(3) - np.outer(c, c))


ZERO_BODY = Body(0.0, np.zeros(3), np.zeros((3, 3)))


def lumped(bodies) -> Body:
    """One rigid body of several in the same frame (parallel-axis theorem)."""
    bodies = list(bodies)
    if len(bodies) == 1:
        return bodies[0]
    m = sum(b.mass_kg for b in bodies)
    if m <= 0.0:
        return Body(0.0, np.zeros(3), sum((b.inertia_kgm2 for b in bodies), np.zeros((3, 3))))
    c = sum(b.mass_kg * b.cog_m for b in bodies) / m
    J = sum(b.origin_inertia() for b in bodies)
    return Body(m, c, J - m * (c @ c * np.eye(3) - np.outer(c, c)))


def tube_body(section, density_kg_m3: float, offset_m, length_m: float) -> Body:
    """The elastic link as a rigid prismatic thin-walled solid along x from offset to offset + L x."""
    lam = density_kg_m3 * section.area_m2          # kg/m
    m = lam * length_m
    i_y, i_z = density_kg_m3 * section.I_y_m4 * length_m, density_kg_m3 * section.I_z_m4 * length_m
    bend = m * length_m**2 / 12.0
    return Body(m, np.asarray(offset_m, float) + np.array([length_m / 2.0, 0.0, 0.0]),
                np.diag([i_y + i_z, i_y + bend, i_z + bend]))


def _tidy(x: float, zero: float) -> float:
    """A derived value without its rounding noise: 0 below `zero`, else 12 significant digits."""
    x = float(x)
    return 0.0 if abs(x) <= zero else float(f"{x:.{_TIDY_DIGITS}g}")


def _tidy_list(values, zero: float) -> list[float]:
    return [_tidy(v, zero) for v in np.asarray(values, float).reshape(-1)]


def _inertia_spec(I, zero: float):
    """3 principal values when the matrix is diagonal, else the 3x3 list (kg m^2)."""
    I = np.array([[_tidy(v, zero) for v in row] for row in np.asarray(I, float)])
    if not (I - np.diag(np.diag(I))).any():
        return [float(v) for v in np.diag(I)]
    I = 0.5 * (I + I.T)
    return [[float(v) for v in row] for row in I]


def body_spec(body: Body) -> dict:
    scale = max(abs(body.inertia_kgm2).max(initial=0.0), abs(body.origin_inertia()).max(initial=0.0))
    return {"mass": _tidy(body.mass_kg, 0.0), "cog": _tidy_list(body.cog_m, _ZERO_ABS),
            "inertia": _inertia_spec(body.inertia_kgm2, _ZERO_REL * scale)}


# ----------------------------------------------------------------------------- export
def _num(x: float) -> str:
    return repr(float(x) + 0.0)         # (+ 0.0: no "-0.0")


def _nums(values) -> str:
    return " ".join(_num(v) for v in np.asarray(values, float).reshape(-1))


def _origin(parent, xyz, rpy=(0.0, 0.0, 0.0)) -> None:
    ET.SubElement(parent, "origin", xyz=_nums(xyz), rpy=_nums(rpy))


def _inertial(link, body: Body) -> None:
    el = ET.SubElement(link, "inertial")
    _origin(el, body.cog_m)
    ET.SubElement(el, "mass", value=_num(body.mass_kg))
    I = body.inertia_kgm2
    ET.SubElement(el, "inertia", ixx=_num(I[0, 0]), ixy=_num(I[0, 1]), ixz=_num(I[0, 2]),
                  iyy=_num(I[1, 1]), iyz=_num(I[1, 2]), izz=_num(I[2, 2]))


def _visual(link, material: str, xyz, rpy, shape: str, **size) -> None:
    el = ET.SubElement(link, "visual")
    _origin(el, xyz, rpy)
    ET.SubElement(ET.SubElement(el, "geometry"), shape, **{k: _nums(v) for k, v in size.items()})
    ET.SubElement(el, "material", name=material)


def _housing_visual(link, joint) -> None:
    """A cylinder along the joint axis at the housing's COG, its mass at VISUAL_DENSITY (length = diameter)."""
    m = joint.housing.mass_kg
    if m <= 0:
        return
    r = (m / (2.0 * math.pi * VISUAL_DENSITY_KG_M3)) ** (1.0 / 3.0)
    rpy = _tidy_list(matrix_rpy(rotation_x_to(joint.axis) @ rpy_matrix([0.0, math.pi / 2, 0.0])), _ZERO_ABS)  # z->x->axis
    _visual(link, "housing", joint.housing.cog_m, rpy, "cylinder", radius=r, length=2 * r)


def _tube_visual(link, lk) -> None:
    s = lk.section
    mid = np.asarray(lk.offset_m, float) + np.array([lk.length_m / 2, 0.0, 0.0])
    if s.profile == "hollow_circle":
        _visual(link, "tube", mid, [0.0, math.pi / 2, 0.0], "cylinder", radius=s.d_m / 2, length=lk.length_m)
    else:
        b, h = (s.a_m, s.a_m) if s.profile == "hollow_square" else (s.b_m, s.h_m)
        _visual(link, "tube", mid, [0.0, 0.0, 0.0], "box", size=[lk.length_m, b, h])


def _fixed(root, name, parent, child, xyz) -> None:
    j = ET.SubElement(root, "joint", name=name, type="fixed")
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    _origin(j, xyz)


def body_link_name(robot: Robot, i: int) -> str:
    """The URDF link of joint i's body: linkK when it carries elastic link K, else <joint>_link."""
    for lk in robot.links:
        if lk.joint == i:
            return lk.name
    return f"{robot.joints[i].name}_link"


def _check_names(robot: Robot) -> None:
    links = [ROOT_LINK, PAYLOAD_LINK, TOOL_LINK] + [body_link_name(robot, i) for i in range(len(robot.joints))]
    links += [f"{lk.name}_tip" for lk in robot.links]
    fixed = [f"{lk.name}_tip_fixed" for lk in robot.links] + [f"{PAYLOAD_LINK}_fixed", f"{TOOL_LINK}_fixed"]
    if len(set(links)) != len(links):
        raise UserError(f"the URDF link names would repeat ({', '.join(links)}): rename the joints")
    for i, j in enumerate(robot.joints):
        if j.name in fixed:
            raise UserError(f"joints.{i + 1}.name = {j.name!r} is the name of a fixed joint of the URDF: rename it")


def extension_document(robot: Robot, materials_file: str | None) -> dict:
    """What URDF cannot carry, in the robot file's schema (joints by name, links by URDF link)."""
    joints = {}
    for j in robot.joints:
        g = j.gearbox
        entry = {"gearbox": {"ratio": g.ratio, "stiffness": g.stiffness_nm_rad, "damping": g.damping_nms_rad,
                             "rotor_inertia": g.rotor_inertia_kgm2, "torque_max": g.torque_max_nm},
                 "control": {"kp": j.kp_nm_rad, "kd": j.kd_nms_rad}, "prescribed": j.prescribed}
        if math.isinf(j.v_max_rad_s):
            entry["limits"] = {"v_max": math.inf}
        joints[j.name] = entry
    links = {}
    for lk in robot.links:
        s = lk.shapes
        links[lk.name] = {"offset": [float(v) for v in lk.offset_m], "length": lk.length_m,
                          "material": lk.material.name, "section": lk.section.to_spec(),
                          "shape_functions": {"kind": s.kind, "v": s.n_v, "w": s.n_w, "theta": s.n_t}}
    spec = robot.spec
    return {"format": EXTENSION_FORMAT, "materials_file": materials_file,
            "gravity": [float(v) for v in robot.gravity_m_s2],
            "control": {"gravity_compensation": robot.gravity_compensation},
            "trajectory": copy.deepcopy(robot.trajectory_spec),
            "simulation": copy.deepcopy(spec.get("simulation") or {}),
            "joints": joints, "links": links}


def export_urdf(robot: Robot, *, base_dir: Path | None = None, extension: bool = True) -> str:
    """The URDF XML text of robot's rigid chain (module doc); base_dir resolves a relative
    materials_file for the extension (the robot file's directory)."""
    _check_names(robot)
    ET.register_namespace("flexrobot", EXTENSION_NS)
    root = ET.Element("robot", name=robot.name)
    for name, rgba in (("housing", HOUSING_RGBA), ("tube", TUBE_RGBA), ("payload", PAYLOAD_RGBA)):
        ET.SubElement(ET.SubElement(root, "material", name=name), "color", rgba=rgba)
    ET.SubElement(root, "link", name=ROOT_LINK)
    carried = {lk.joint: lk for lk in robot.links}
    parent = ROOT_LINK
    for i, j in enumerate(robot.joints):
        name = body_link_name(robot, i)
        el = ET.SubElement(root, "joint", name=j.name, type="revolute")
        ET.SubElement(el, "parent", link=parent)
        ET.SubElement(el, "child", link=name)
        rpy = robot.spec["joints"][i].get("rpy")
        _origin(el, j.offset_m, [float(v) for v in rpy] if rpy is not None else matrix_rpy(j.rotation))
        ET.SubElement(el, "axis", xyz=_nums(j.axis))
        v_max = j.v_max_rad_s if math.isfinite(j.v_max_rad_s) else UNLIMITED_VELOCITY_RAD_S
        ET.SubElement(el, "limit", lower=_num(j.q_min_rad), upper=_num(j.q_max_rad),
                      effort=_num(j.gearbox.torque_max_nm), velocity=_num(v_max))
        link = ET.SubElement(root, "link", name=name)
        h = j.housing
        housing = Body(h.mass_kg, np.asarray(h.cog_m, float), np.asarray(h.inertia_kgm2, float))
        lk = carried.get(i)
        if lk is None:
            _inertial(link, housing)
            _housing_visual(link, j)
            parent = name
            continue
        tube = tube_body(lk.section, lk.material.density_kg_m3, lk.offset_m, lk.length_m)
        _inertial(link, lumped([housing, tube]))
        _housing_visual(link, j)
        _tube_visual(link, lk)
        parent = f"{lk.name}_tip"
        ET.SubElement(root, "link", name=parent)
        _fixed(root, f"{parent}_fixed", name, parent, np.asarray(lk.offset_m, float) + [lk.length_m, 0.0, 0.0])
    _fixed(root, f"{PAYLOAD_LINK}_fixed", parent, PAYLOAD_LINK, [0.0, 0.0, 0.0])
    link = ET.SubElement(root, "link", name=PAYLOAD_LINK)
    p = robot.payload
    _inertial(link, Body(p.mass_kg, np.asarray(p.cog_m, float), np.asarray(p.inertia_kgm2, float)))
    if p.mass_kg > 0:
        r = (3.0 * p.mass_kg / (4.0 * math.pi * VISUAL_DENSITY_KG_M3)) ** (1.0 / 3.0)
        _visual(link, "payload", p.cog_m, [0.0, 0.0, 0.0], "sphere", radius=r)
    _fixed(root, f"{TOOL_LINK}_fixed", PAYLOAD_LINK, TOOL_LINK, robot.ee_offset_m)
    ET.SubElement(root, "link", name=TOOL_LINK)
    if extension:
        ext = ET.SubElement(root, EXTENSION_TAG, format=str(EXTENSION_FORMAT))
        ext.text = "\n" + dump_yaml(extension_document(robot, _materials_path(robot, base_dir)),
                                         sort_keys=False, default_flow_style=None)
    ET.indent(root)
    head = ("<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<!-- flexrobot urdf export: the rigid chain (elastic "
            "links as rigid tubes)" + ("; gearboxes, sections and the load case in the extension element" if extension
                                       else "") + " -->\n")
    return head + ET.tostring(root, encoding="unicode") + "\n"


def run_urdf(robot_yaml: str) -> str:
    """export_urdf of a run's robot description (SimResult.robot_yaml, META_RUN robot_yaml): the
    /robot_description a run file carries (bag.write_run_mcap), equal to sim_node's for the same
    robot; a UserError when the text is no valid robot description."""
    return export_urdf(parse_robot(parse_yaml(robot_yaml)))


def _materials_path(robot: Robot, base_dir: Path | None) -> str | None:
    mfile = robot.spec.get("materials_file")
    if mfile is None:
        return None
    p = Path(mfile)
    return str(p if p.is_absolute() or base_dir is None else (base_dir / p).resolve())


# ----------------------------------------------------------------------------- import: parsing
@dataclass(frozen=True)
class UrdfJoint:
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray            # 4x4, child joint frame in the parent link frame (at q = 0)
    axis: np.ndarray              # (3,) unit
    lower: float | None
    upper: float | None
    velocity: float | None
    effort: float | None


@dataclass(frozen=True)
class UrdfLink:
    name: str
    inertial: Body | None         # in the link frame


@dataclass(frozen=True)
class UrdfChain:
    """A parsed URDF: its name, links by name, joints from the root to the leaf, the extension."""

    name: str
    root: str
    links: dict[str, UrdfLink]
    joints: list[UrdfJoint]       # chain order
    extension: dict | None


JOINT_TYPES = ("revolute", "continuous", "fixed")


def _floats(text, n: int, what: str) -> np.ndarray:
    try:
        vals = [float(v) for v in str(text).replace(",", " ").split()]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise UserError(f"{what} = {text!r} must be {n} finite number{'s' if n > 1 else ''}")
    return np.array(vals)


def _attr(el, name: str, what: str, *, default=None):
    v = el.get(name)
    if v is None:
        if default is None:
            raise UserError(f"{what} has no {name!r} attribute")
        return default
    return v


def _origin_of(el, what: str) -> np.ndarray:
    o = el.find("origin")
    if o is None:
        return np.eye(4)
    xyz = _floats(o.get("xyz", "0 0 0"), 3, f"{what} origin xyz")
    rpy = _floats(o.get("rpy", "0 0 0"), 3, f"{what} origin rpy")
    return transform(rpy_matrix(rpy), xyz)


def _parse_inertial(el, what: str) -> Body | None:
    inertial = el.find("inertial")
    if inertial is None:
        return None
    where = f"{what} <inertial>"
    mass_el = inertial.find("mass")
    if mass_el is None:
        raise UserError(f"{where} has no <mass>")
    m = float(_floats(_attr(mass_el, "value", f"{where} <mass>"), 1, f"{where} mass value")[0])
    if m < 0:
        raise UserError(f"{where} mass value = {m:g} kg must be >= 0")
    iel = inertial.find("inertia")
    if iel is None:
        raise UserError(f"{where} has no <inertia>")
    v = {k: float(_floats(_attr(iel, k, f"{where} <inertia>"), 1, f"{where} inertia {k}")[0])
         for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    I = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]])
    return Body(m, np.zeros(3), I).moved(_origin_of(inertial, where))


def _opt_float(el, name: str, what: str) -> float | None:
    if el is None or el.get(name) is None:
        return None
    return float(_floats(el.get(name), 1, f"{what} {name}")[0])


def _parse_joint(el) -> UrdfJoint:
    name = _attr(el, "name", "a <joint>")
    what = f"joint {name!r}"
    jtype = _attr(el, "type", what)
    if jtype not in JOINT_TYPES:
        raise UserError(f"{what} is {jtype!r}: flexrobot's chains have revolute (or continuous) and fixed "
                        f"joints only")
    ends = {}
    for tag in ("parent", "child"):
        e = el.find(tag)
        if e is None:
            raise UserError(f"{what} has no <{tag}>")
        ends[tag] = _attr(e, "link", f"{what} <{tag}>")
    axis_el = el.find("axis")
    axis = _floats(axis_el.get("xyz", "1 0 0"), 3, f"{what} axis xyz") if axis_el is not None else np.array([1.0, 0, 0])
    norm = float(np.linalg.norm(axis))
    if jtype != "fixed" and norm == 0:
        raise UserError(f"{what} axis xyz is the zero vector")
    limit = el.find("limit")
    if jtype == "revolute" and limit is None:
        raise UserError(f"{what} is revolute and has no <limit> (URDF requires lower, upper, effort, velocity)")
    return UrdfJoint(name=name, type=jtype, parent=ends["parent"], child=ends["child"], origin=_origin_of(el, what),
                     axis=axis / norm if norm else axis,
                     lower=_opt_float(limit, "lower", f"{what} limit") if jtype == "revolute" else None,
                     upper=_opt_float(limit, "upper", f"{what} limit") if jtype == "revolute" else None,
                     velocity=_opt_float(limit, "velocity", f"{what} limit"),
                     effort=_opt_float(limit, "effort", f"{what} limit"))


def _parse_extension(root, source: str) -> dict | None:
    found = root.findall(EXTENSION_TAG)
    if not found:
        return None
    if len(found) > 1:
        raise UserError(f"URDF {source!r} has {len(found)} <flexrobot:extension> elements (one at most)")
    try:
        doc = parse_yaml(found[0].text or "")
    except yaml.YAMLError as exc:
        raise UserError(f"URDF {source!r}: <flexrobot:extension> is not valid YAML ({exc.problem})") from None
    if not isinstance(doc, dict) or doc.get("format") != EXTENSION_FORMAT:
        raise UserError(f"URDF {source!r}: <flexrobot:extension> is not a format {EXTENSION_FORMAT} flexrobot "
                        f"extension (export it again, or import with --no-extension)")
    for key in ("joints", "links"):
        if not isinstance(doc.get(key, {}), dict):
            raise UserError(f"URDF {source!r}: <flexrobot:extension> {key} must be a mapping by name")
    return doc


def parse_urdf(text: str, source: str = "URDF") -> UrdfChain:
    """The serial chain of a URDF document; UserError (one line naming the element) otherwise."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise UserError(f"URDF {source!r} does not parse as XML: {exc}") from None
    if root.tag != "robot":
        raise UserError(f"URDF {source!r}: the root element is <{root.tag}>, not <robot>")
    links: dict[str, UrdfLink] = {}
    for el in root.findall("link"):
        name = _attr(el, "name", "a <link>")
        if name in links:
            raise UserError(f"URDF {source!r}: link {name!r} is defined twice")
        links[name] = UrdfLink(name, _parse_inertial(el, f"link {name!r}"))
    joints = [_parse_joint(el) for el in root.findall("joint")]
    names = [j.name for j in joints]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise UserError(f"URDF {source!r}: joint {dup!r} is defined twice")
    parent_of: dict[str, UrdfJoint] = {}
    children: dict[str, list[UrdfJoint]] = {n: [] for n in links}
    for j in joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise UserError(f"URDF {source!r}: joint {j.name!r} names link {end!r}, which the URDF does not define")
        if j.child in parent_of:
            raise UserError(f"URDF {source!r}: link {j.child!r} is the child of two joints "
                            f"({parent_of[j.child].name}, {j.name})")
        parent_of[j.child] = j
        children[j.parent].append(j)
    if not links:
        raise UserError(f"URDF {source!r} defines no links")
    roots = [n for n in links if n not in parent_of]
    if len(roots) != 1:
        raise UserError(f"URDF {source!r} has {len(roots)} root links ({', '.join(roots) or 'none: a loop'}): "
                        f"a robot is one tree")
    for n, ch in children.items():
        if len(ch) > 1:
            raise UserError(f"URDF {source!r} is not a serial chain: link {n!r} has {len(ch)} child joints "
                            f"({', '.join(j.name for j in ch)}); flexrobot models serial robots")
    chain, here = [], roots[0]
    while children[here]:
        j = children[here][0]
        chain.append(j)
        here = j.child
    if len(chain) != len(joints):
        raise UserError(f"URDF {source!r}: {len(joints) - len(chain)} joints form a loop apart from the chain")
    return UrdfChain(name=root.get("name") or "robot", root=roots[0], links=links, joints=chain,
                     extension=_parse_extension(root, source))


# ----------------------------------------------------------------------------- import: options
@dataclass(frozen=True)
class ElasticSpec:
    """An elastic link named on the command line: URDF link, section mapping, material (or None)."""

    link: str
    section: dict
    material: str | None


def parse_elastic(text: str) -> ElasticSpec:
    """'LINK=profile:a:t[:material]' (hollow_rectangle: b:h:t, hollow_circle: d:t; sizes in m)."""
    usage = ("must be LINK=profile:sizes[:material], e.g. link1=hollow_square:0.035:0.004 "
             f"(profiles: {_PROFILE_FORMS}; m)")
    link, eq, rest = text.partition("=")
    link = link.strip()
    if not eq or not link or not rest:
        raise UserError(f"--elastic {text!r} {usage}")
    profile, *parts = rest.split(":")
    if profile not in PROFILE_SIZES:
        raise UserError(f"--elastic {text!r}: profile {profile!r} is not one of {', '.join(PROFILE_SIZES)}")
    keys = PROFILE_SIZES[profile]
    if len(parts) < len(keys):
        raise UserError(f"--elastic {text!r}: {profile} needs {len(keys)} sizes ({':'.join(keys)}), "
                        f"got {len(parts)}; {usage}")
    section: dict = {"profile": profile}
    for key, raw in zip(keys, parts, strict=False):
        try:
            section[key] = float(raw)
        except ValueError:
            raise UserError(f"--elastic {text!r}: {key} = {raw!r} is not a number (m)") from None
    material = ":".join(parts[len(keys):]).strip() or None
    make_section(section, where=f"--elastic {link}")      # the sizes' checks, named after the option
    return ElasticSpec(link, section, material)


def parse_joint_value(text: str, option: str) -> tuple[str | None, float]:
    """'[JOINT=]VALUE' -> (joint name or None for every joint, value)."""
    name, eq, raw = text.rpartition("=")
    name = name.strip() if eq else None
    if eq and not name:
        raise UserError(f"{option} {text!r} must be [JOINT=]VALUE")
    try:
        value = float(raw)
    except ValueError:
        raise UserError(f"{option} {text!r}: {raw!r} is not a number") from None
    if not math.isfinite(value):
        raise UserError(f"{option} {text!r} must be a finite number")
    return name, value


# ----------------------------------------------------------------------------- import: the robot
@dataclass
class _Walk:
    """State of the chain walk: frames in our model's sense (joint frames and elastic tips)."""

    joints: list = field(default_factory=list)        # (UrdfJoint, offset, R, axis, housing Body)
    links: list = field(default_factory=list)         # (joint index, URDF link, offset, length, ElasticSpec)
    pending: list = field(default_factory=list)       # fixed bodies in the current frame
    frame: str = "world"                              # world | joint | tip
    T: np.ndarray = field(default_factory=lambda: np.eye(4))   # current URDF frame in the model frame


def _material(name: str, materials_file: str | None, where: str):
    try:
        return get_material(name, materials_file)
    except UserError as exc:
        raise UserError(f"{where}: {exc}") from None


def _housing(total: Body, tube: Body, link: str) -> Body:
    """The link's inertial minus its tube: the housing (UserError when the tube is heavier)."""
    m = total.mass_kg - tube.mass_kg
    if m < -1e-9 * total.mass_kg:
        raise UserError(f"URDF link {link!r}: its <inertial> mass {total.mass_kg:g} kg is below the {tube.mass_kg:g} kg "
                        f"of its elastic tube (section x density x length): the link's inertial must include the "
                        f"tube (flexrobot keeps the rest as the joint's housing)")
    J = total.origin_inertia() - tube.origin_inertia()
    if m <= _ZERO_REL * max(total.mass_kg, 1e-300):
        m, c = 0.0, np.zeros(3)
        I = J
    else:
        c = (total.mass_kg * total.cog_m - tube.mass_kg * tube.cog_m) / m
        I = J - m * (c @ c * np.eye(3) - np.outer(c, c))
    I = 0.5 * (I + I.T)
    scale = max(abs(total.origin_inertia()).max(), 1e-300)
    if np.linalg.eigvalsh(I).min() < -1e-9 * scale:
        raise UserError(f"URDF link {link!r}: its <inertia> is smaller than its elastic tube's: the link's inertial "
                        f"must include the tube (flexrobot keeps the rest as the joint's housing)")
    I[abs(I) <= _ZERO_REL * scale] = 0.0
    return Body(m, c, I)


def _walk(chain: UrdfChain, elastic: dict[str, ElasticSpec], in_inertial: dict[str, ElasticSpec], ext_links: dict,
          materials_file: str | None, source: str) -> _Walk:
    """Walk the chain from the root (module doc); in_inertial: the tube each elastic link's URDF
    inertial includes (the exported one, or the one given)."""
    w = _Walk()
    for k, uj in enumerate(chain.joints):
        child = chain.links[uj.child]
        if uj.type == "fixed":
            w.T = w.T @ uj.origin
            if child.name in elastic:
                raise UserError(f"--elastic {child.name}: URDF link {child.name!r} hangs from the fixed joint "
                                f"{uj.name!r}; an elastic link is the child of a revolute joint")
            if child.inertial is not None and w.frame != "world":     # (the world's bodies never move)
                w.pending.append(child.inertial.moved(w.T))
            continue
        if w.pending and any(b.mass_kg > 0 for b in w.pending):
            if w.frame == "tip":
                raise UserError(f"URDF {source!r}: link(s) with mass between the tip of elastic link "
                                f"{w.links[-1][1]!r} and joint {uj.name!r}: flexrobot carries no body there "
                                f"(move the mass into {chain.links[uj.child].name!r} or make it massless)")
            j_prev = w.joints[-1]
            w.joints[-1] = (*j_prev[:4], lumped([j_prev[4], *w.pending]))
        w.pending = []
        O = w.T @ uj.origin
        if child.inertial is None:
            raise UserError(f"URDF {source!r}: link {child.name!r} (moved by joint {uj.name!r}) has no <inertial>")
        offset, R, axis, body = O[:3, 3], O[:3, :3], uj.axis, child.inertial
        spec = elastic.get(child.name)
        if spec is None:
            w.joints.append((uj, offset, R, axis, body))
            w.frame, w.T = "joint", np.eye(4)
            continue
        tip = chain.joints[k + 1] if k + 1 < len(chain.joints) else None
        if tip is None:
            raise UserError(f"--elastic {child.name}: URDF link {child.name!r} is the last of the chain; an "
                            f"elastic link ends at its child joint (add a fixed joint to a tip frame)")
        p = tip.origin[:3, 3]
        ext = ext_links.get(child.name)
        where = f"--elastic {child.name}"
        if ext is not None:
            l_off, length = np.array(ext["offset"]), ext["length"]
            Q = np.eye(3)
            if np.linalg.norm(p - l_off - [length, 0.0, 0.0]) > 1e-9 * max(1.0, float(np.linalg.norm(p))):
                raise UserError(f"URDF {source!r}: the tip of link {child.name!r} (origin of joint {tip.name!r}) is not "
                                f"where <flexrobot:extension> puts it (the URDF was edited?); import with "
                                f"--no-extension to take the URDF alone")
        else:
            length = float(np.linalg.norm(p))
            if length == 0.0:
                raise UserError(f"{where}: its child joint {tip.name!r} sits at the link's origin: an elastic link "
                                f"needs a length (the distance to its tip)")
            l_off, Q = np.zeros(3), rotation_x_to(p)
        held = in_inertial[child.name]
        material = _material(held.material, materials_file, where)
        tube = tube_body(make_section(held.section, where=where), material.density_kg_m3, l_off, length)
        housing = _housing(body.moved(inverse(transform(Q, np.zeros(3)))), tube, child.name)
        w.joints.append((uj, offset, R @ Q, Q.T @ axis, housing))
        w.links.append((len(w.joints) - 1, child.name, l_off, length, spec))
        w.frame = "tip"
        w.T = inverse(transform(Q, Q @ (l_off + [length, 0.0, 0.0])))
    if not w.joints:
        raise UserError(f"URDF {source!r} has no revolute joint: nothing moves")
    return w


def _joint_spec(uj, offset, R, axis, housing, ext: dict, options: dict) -> dict:
    """One joint's mapping; gear and control values: option for the joint, for all, extension, default."""
    def value(key):
        for scope in (options.get(uj.name, {}), options.get(None, {})):
            if key in scope:
                return scope[key]
        for part in ("gearbox", "control"):
            if isinstance(ext.get(part), dict) and key in ext[part]:
                return ext[part][key]
        if key == "torque_max" and uj.effort is not None and uj.effort > 0:
            return uj.effort
        return JOINT_DEFAULTS[key]

    spec = {"name": uj.name, "offset": _tidy_list(offset, _ZERO_ABS), "rpy": _tidy_list(matrix_rpy(R), _ZERO_ABS),
            "axis": _tidy_list(axis, _ZERO_ABS),
            "gearbox": {k: value(k) for k in GEAR_KEYS},
            "housing": body_spec(housing),
            "control": {"kp": value("kp"), "kd": value("kd")}}
    limits = {}
    if uj.lower is not None:
        limits["q_min"] = uj.lower
    if uj.upper is not None:
        limits["q_max"] = uj.upper
    if uj.velocity is not None and uj.velocity > 0:
        limits["v_max"] = uj.velocity
    if isinstance(ext.get("limits"), dict):
        limits.update(ext["limits"])
    if limits:
        spec["limits"] = limits
    if ext.get("prescribed"):
        spec["prescribed"] = True
    return spec


def _placeholder_trajectory(joints: list[dict]) -> dict:
    start, goal, v_max = [], [], []
    for j in joints:
        lim = j.get("limits", {})
        lo, hi = lim.get("q_min", -math.pi), lim.get("q_max", math.pi)
        q0 = min(max(0.0, lo), hi)
        q1 = q0 + PLACEHOLDER_STEP_RAD if q0 + PLACEHOLDER_STEP_RAD <= hi else max(lo, q0 - PLACEHOLDER_STEP_RAD)
        start.append(q0)
        goal.append(q1)
        v_max.append(min(PLACEHOLDER_LIMITS["v_max"], lim.get("v_max", math.inf)))
    n = len(joints)
    return {"waypoints": [start, goal], "v_max": v_max, "a_max": [PLACEHOLDER_LIMITS["a_max"]] * n,
            "j_max": [PLACEHOLDER_LIMITS["j_max"]] * n, "dwell": PLACEHOLDER_LIMITS["dwell"],
            "cycles": PLACEHOLDER_LIMITS["cycles"]}


def _checked_ext_link(name: str, entry, source: str) -> dict:
    """An extension's link entry with the types the walk relies on (the rest parse_robot checks)."""
    where = f"URDF {source!r}: <flexrobot:extension> links.{name}"
    if not isinstance(entry, dict):
        raise UserError(f"{where} must be a mapping")
    try:
        out = {**entry, "offset": [float(v) for v in entry.get("offset", [0.0, 0.0, 0.0])],
               "length": float(entry["length"])}
    except (KeyError, TypeError, ValueError):
        raise UserError(f"{where} needs an offset (3 numbers, m) and a length (m)") from None
    if len(out["offset"]) != 3 or not all(math.isfinite(v) for v in [*out["offset"], out["length"]]):
        raise UserError(f"{where} needs an offset (3 numbers, m) and a length (m)")
    material = entry.get("material", DEFAULT_MATERIAL)
    if not isinstance(material, str) or not isinstance(entry.get("section"), dict):
        raise UserError(f"{where} needs a material name and a section mapping")
    return {**out, "material": material}


def _shipped_section(key: str):
    return copy.deepcopy(read_yaml(config_file(DEFAULT_ROBOT), "robot").get(key))


def import_urdf(chain: UrdfChain, elastic=(), *, joint_options: dict | None = None,
                materials_file: str | None = None, use_extension: bool = True) -> dict:
    """Our robot mapping (the robot file's schema, not yet validated: robot.parse_robot) of a
    parsed URDF chain plus its elastic links; joint_options: {joint name or None (= all):
    {gear/control key: value}} override the extension and JOINT_DEFAULTS."""
    ext = (chain.extension if use_extension else None) or {}
    ext_joints, ext_links = ext.get("joints") or {}, ext.get("links") or {}
    names = {j.name for j in chain.joints if j.type != "fixed"}
    for kind, entries, known in (("joint", ext_joints, names), ("link", ext_links, chain.links)):
        stray = [n for n in entries if n not in known]
        if stray:
            raise UserError(f"URDF {chain.name!r}: <flexrobot:extension> names the {kind} {stray[0]!r}, which the URDF "
                            f"does not have (the URDF was edited?); import with --no-extension to take the URDF alone")
    ext_links = {n: _checked_ext_link(n, e, chain.name) for n, e in ext_links.items()}
    ext_joints = {n: e if isinstance(e, dict) else {} for n, e in ext_joints.items()}
    exported = {n: ElasticSpec(n, e["section"], e["material"]) for n, e in ext_links.items()}
    specs = dict(exported)
    for spec in elastic:
        if spec.link not in chain.links:
            raise UserError(f"--elastic {spec.link}: the URDF has no link {spec.link!r} "
                            f"(links: {', '.join(chain.links)})")
        old = specs.get(spec.link)
        material = spec.material or (old.material if old is not None else DEFAULT_MATERIAL)
        section = spec.section
        if old is not None and isinstance(old.section, dict) and old.section.get("profile") == section["profile"]:
            section = {**old.section, **section}      # the exported torsion model and stress points stay
        specs[spec.link] = ElasticSpec(spec.link, section, material)
    # an exported link's inertial holds the exported tube; a plain URDF's the one given
    in_inertial = {n: exported.get(n, s) for n, s in specs.items()}
    mfile = materials_file if materials_file is not None else ext.get("materials_file")
    if mfile is not None and not isinstance(mfile, str):
        raise UserError(f"URDF {chain.name!r}: <flexrobot:extension> materials_file = {mfile!r} must be a path")
    options = joint_options or {}
    for jn in options:
        if jn is not None and jn not in names:
            raise UserError(f"the URDF has no revolute joint {jn!r} (joints: {', '.join(sorted(names))})")
    w = _walk(chain, specs, in_inertial, ext_links, mfile, chain.name)
    joints = [_joint_spec(uj, off, R, ax, h, ext_joints.get(uj.name) or {}, options) for uj, off, R, ax, h in w.joints]
    links = []
    for i, link, l_off, length, spec in w.links:
        entry = {"joint": joints[i]["name"], "length": length if link in ext_links else _tidy(length, 0.0),
                 "offset": _tidy_list(l_off, _ZERO_ABS), "material": spec.material, "section": dict(spec.section)}
        shapes = (ext_links.get(link) or {}).get("shape_functions")
        if shapes is not None:
            entry["shape_functions"] = shapes
        links.append(entry)
    payload = lumped(w.pending) if w.pending else ZERO_BODY
    out = {"name": chain.name, "materials_file": mfile,
           "gravity": ext.get("gravity", [0.0, 0.0, -9.81]), "joints": joints, "links": links,
           "payload": body_spec(payload), "end_effector": {"offset": _tidy_list(w.T[:3, 3], _ZERO_ABS)},
           "control": ext.get("control") or _shipped_section("control"),
           "trajectory": ext.get("trajectory") or _placeholder_trajectory(joints),
           "simulation": ext.get("simulation") or _shipped_section("simulation")}
    return out


__all__ = ["EXTENSION_NS", "JOINT_DEFAULTS", "ElasticSpec", "UrdfChain", "export_urdf", "import_urdf",
           "parse_elastic", "parse_joint_value", "parse_urdf"]
