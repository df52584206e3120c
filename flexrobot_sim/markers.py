"""The deformed arm as ``visualization_msgs/MarkerArray`` (topics.ARM_MARKERS) for Foxglove and RViz.

Pure: coordinates in, markers (and their exact CDR bytes) out. One MarkerArray per display frame,
in frame ``frame_id`` (z up, m), with these namespaces (ids from 0):

- ``links_x<k>``        one LINE_STRIP per elastic link: root, Gauss-slice centres, tip of the deflected
                        centre line, elastic coordinates q_e times the exaggeration k (eq. (1))
- ``skeleton``          LINE_LIST of the rigid connectors (base -> housing -> link root, tip -> next housing,
                        last tip -> end effector) of the displayed robot
- ``housings``          one CUBE per joint housing at its COG, turned with the joint frame
- ``payload``           SPHERE at the payload COG
- ``ee_desired_path``, ``ee_actual_path``  LINE_STRIP of the true (not exaggerated) end effector over the
                        last ``path_points`` display frames
- ``critical_points``   SPHERE_LIST of the stress points on the link root sections, coloured by the
                        utilisation sigma_a / sigma_D,a* (green 0 -> red >= 1) once a fatigue result
                        carries it (``<point>.utilisation`` on topics.FATIGUE), grey before.

The geometry is the simulator's kinematics (flexrobot_sim.dynamics.kinematics.centre_line: chain of
joint offsets, fixed rotations and axis rotations; eq. (1) for the link points), evaluated for all
frames of a chunk at once with numpy: one centre_line call per frame costs several times a frame's
share of the batch (test_markers checks the two agree to 1e-12; benchmarks/ros_bench.py prints
both). The bytes of a frame come from a template of the array with the per-frame values scattered
in, so a frame costs O(1) Python steps.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np

from flexrobot_common import cdr, topics
from flexrobot_common.errors import UserError
from flexrobot_common.yaml_file import parse_yaml
from flexrobot_sim.dynamics.model import build_model
from flexrobot_sim.robot import parse_robot

MARKER_TYPE = topics.SIM_TOPICS[topics.ARM_MARKERS]
# visualization_msgs/Marker type constants
CUBE, SPHERE, LINE_STRIP, LINE_LIST, SPHERE_LIST = 1, 2, 4, 5, 7

LINK_RGBA = (0.67, 0.75, 0.90, 1.0)
SKELETON_RGBA = (0.45, 0.45, 0.45, 1.0)
HOUSING_RGBA = (0.85, 0.85, 0.85, 1.0)
PAYLOAD_RGBA = (0.94, 0.47, 0.16, 1.0)
DESIRED_RGBA = (0.31, 0.78, 0.47, 1.0)
ACTUAL_RGBA = (0.94, 0.47, 0.16, 1.0)
UNKNOWN_RGBA = (0.6, 0.6, 0.6, 1.0)          # a critical point before any fatigue result
HOUSING_SIZE_M = 0.08
PAYLOAD_SIZE_M = 0.06
PATH_WIDTH_M = 0.004
POINT_SIZE_M = 0.012
SKELETON_WIDTH_M = 0.01


@dataclass(frozen=True)
class MarkerSettings:
    """Display parameters (sim_node: marker_rate_hz, frame_id, marker_exaggeration)."""

    rate_hz: float = 30.0           # frames per second of sim time; 0 = no markers
    frame_id: str = "world"
    exaggeration: float = 20.0      # elastic coordinates x this in the drawn links
    path_points: int = 60           # end-effector path length, frames (2 s at 30 Hz)

    def __post_init__(self):
        if not (isinstance(self.rate_hz, int | float) and math.isfinite(self.rate_hz) and self.rate_hz >= 0):
            raise UserError(f"marker_rate_hz = {self.rate_hz!r} must be a number >= 0 (0 = no markers)")
        if not (isinstance(self.exaggeration, int | float) and math.isfinite(self.exaggeration)
                and self.exaggeration > 0):
            raise UserError(f"marker_exaggeration = {self.exaggeration!r} must be a number > 0")
        if not isinstance(self.frame_id, str) or not self.frame_id.strip():
            raise UserError(f"frame_id = {self.frame_id!r} must be a non-empty frame name")
        if int(self.path_points) < 2:
            raise UserError(f"path_points = {self.path_points!r} must be >= 2")

    @property
    def links_ns(self) -> str:
        """The link namespace, stating the exaggeration: links_x20, links_x2.5."""
        return f"links_x{self.exaggeration:g}"


# --- geometry -----------------------------------------------------------------------------------

# Every product is numpy's matmul over stacks of small matrices (..., 3, 3) @ (..., 3, k): one call
# for all frames, and each frame's product is computed on its own (a stack is looped matrix by
# matrix), so a sample's frame is the same bits however many frames are computed together (sim_node's
# chunks and write_run_mcap's whole run agree). A product (F, n) @ (n, m) as one 2-D matmul would not
# be: BLAS blocks its rows differently with F.
def _rotation_terms(R: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(3, 9): R Rot(a, angle) = T0 + cos(angle) T1 + sin(angle) T2 (Rodrigues), rows T_i flattened,
    for a fixed rotation R and a unit axis a: T0 = R a a^T, T1 = R (I - a a^T), T2 = R [a]x
    (kinematics._rot_axis_into)."""
    a = np.asarray(axis, dtype=float)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    aa = np.outer(a, a)
    return np.stack([R @ aa, R @ (np.eye(3) - aa), R @ K]).reshape(3, 9)


# Rx, Ry, Rz: the tip rotation R_xyz(Phi q) = Rx(phi0) Ry(phi1) Rz(phi2) (kinematics._cardan_xyz)
_CARDAN_TERMS = np.stack([_rotation_terms(np.eye(3), e) for e in np.eye(3)])


def _rotations(terms: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(F, k, 3, 3) rotations of k axes (terms (k, 3, 9), as _rotation_terms) at angles (F, k): one
    product [1, cos, sin] @ terms for all frames and axes."""
    coef = np.empty(angle.shape + (1, 3))                     # (F, k, 1, 3)
    coef[..., 0, 0] = 1.0
    np.cos(angle, out=coef[..., 0, 1])
    np.sin(angle, out=coef[..., 0, 2])
    return (coef @ terms).reshape(angle.shape + (3, 3))


def _quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), x y z w, of proper rotation matrices R (..., 3, 3)."""
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    q = np.empty(R.shape[:-2] + (4,))
    q[..., 0] = 1 + m00 - m11 - m22
    q[..., 1] = 1 - m00 + m11 - m22
    q[..., 2] = 1 - m00 - m11 + m22
    q[..., 3] = 1 + m00 + m11 + m22
    q = 0.5 * np.sqrt(np.maximum(q, 0.0))
    q[..., 0] = np.copysign(q[..., 0], R[..., 2, 1] - R[..., 1, 2])
    q[..., 1] = np.copysign(q[..., 1], R[..., 0, 2] - R[..., 2, 0])
    q[..., 2] = np.copysign(q[..., 2], R[..., 1, 0] - R[..., 0, 1])
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


@dataclass
class ArmFrames:
    """The displayed robot at F frames (world, m)."""

    links: list                 # per link (F, n_slices + 2, 3): root, slice centres, tip
    housings: np.ndarray        # (F, nj, 3) housing COGs
    housing_quat: np.ndarray    # (F, nj, 4) joint frame orientation, x y z w
    payload: np.ndarray         # (F, 3)
    ee: np.ndarray              # (F, 3) end effector of the displayed robot
    segments: np.ndarray        # (F, k, 2, 3) rigid connectors, as centre_line's
    points: np.ndarray          # (F, n_points, 3) stress points on the root sections


@dataclass
class _LinkTerms:
    """One link's Ritz tables, side by side, so that a frame's points take one product q_e @ M."""

    e0: int
    ne: int
    n_pts: int                  # root + slices + tip
    xi: np.ndarray              # (n_pts,) axial station of each point (0 at the root, L at the tip)
    M: np.ndarray               # (ne, n_pts * ne + n_pts * 2 + 3): q @ M = (H_k q per point, (v, w) per
    #                             point, tip angles Phi q), so q^T H_k q = (H_k q) . q


class ArmGeometry:
    """The constant arrays of a robot's model needed to draw it (ModelData of build_model)."""

    def __init__(self, D, point_yz, point_link, point_names, link_width_m):
        self.D = D
        self.point_yz = np.asarray(point_yz, dtype=float).reshape(-1, 2)   # section coordinates of the points
        self.point_link = np.asarray(point_link, dtype=np.int64)           # link of each point
        self.point_names = list(point_names)
        self.link_width_m = np.asarray(link_width_m, dtype=float)          # outer size of each section
        self.point_yz3 = np.column_stack([np.zeros(len(self.point_yz)), self.point_yz])
        self.joint_terms = np.stack([_rotation_terms(R, a) for a, R in zip(
            np.asarray(D.j_axis, dtype=float), np.asarray(D.j_R, dtype=float), strict=True)])   # (nj, 3, 9)
        # the rigid connectors as centre_line draws them, as pairs of chain nodes (base, then per joint
        # its housing and, with a link, the link's root and tip; last the end effector): each node
        # from the previous one, except root -> tip (the elastic link itself)
        kinds = [k for lk in np.asarray(D.j_link) for k in ("h",) + (("r", "t") if lk >= 0 else ())] + ["e"]
        self.connectors = np.array([(i, i + 1) for i, k in enumerate(kinds) if k != "t"])
        self.links = []
        for lk in range(D.l_L.size):
            e0, ne, npk = int(D.l_e0[lk]), int(D.l_ne[lk]), int(D.l_np[lk])
            # the root is a point with G = H = 0 (clamped), then the Gauss slices, then the tip
            H = np.concatenate([np.zeros((1, ne, ne)), D.l_H[lk, :npk, :ne, :ne], D.t_H[lk, None, :ne, :ne]])
            G = np.concatenate([np.zeros((1, 2, ne)), D.l_G[lk, :npk, :, :ne], D.t_G[lk, None, :, :ne]])
            xi = np.concatenate([[0.0], D.l_xi[lk, :npk], [D.l_L[lk]]])
            M = np.concatenate([H.transpose(1, 0, 2).reshape(ne, -1), G.transpose(2, 0, 1).reshape(ne, -1),
                                D.t_Phi[lk, :, :ne].T], axis=1)
            self.links.append(_LinkTerms(e0, ne, npk + 2, xi, M))

    @classmethod
    def of(cls, robot, model) -> ArmGeometry:
        yz, lk_of, names, width = [], [], [], []
        for lk, link in enumerate(robot.links):
            pts = link.section.stress_points
            for p in pts:
                yz.append((p.y_m, p.z_m))
                lk_of.append(lk)
                names.append(f"{link.name}.root.{p.name}")       # as dynamics.stress names them
            width.append(2.0 * max((max(abs(p.y_m), abs(p.z_m)) for p in pts), default=0.01))
        return cls(model.data, yz, lk_of, names, width)

    def frames(self, q_A: np.ndarray, q_e: np.ndarray) -> ArmFrames:
        """The robot at F states: link angles q_A (F, nj), elastic coordinates q_e (F, ne) as drawn
        (already exaggerated). The chain of kinematics.chain: joint offset, fixed rotation, axis
        rotation, housing, link offset, link points r = r_root + A_root (xi - q^T H q / 2, v, w)
        (eq. (1)), tip frame A_root R_xyz(Phi q)."""
        D = self.D
        q_A = np.atleast_2d(np.asarray(q_A, dtype=float))
        F, nj = q_A.shape
        q_e = np.asarray(q_e, dtype=float).reshape(F, -1)
        R_joint = _rotations(self.joint_terms, q_A)          # (F, nj, 3, 3): R_j Rot(a_j, q_j), all joints
        r = np.zeros((F, 3))
        A = np.broadcast_to(np.eye(3), (F, 3, 3))   # the base frame
        nodes = [r]                                 # base, then housing, root, tip, ... in chain order
        hous = np.empty((F, nj, 3))
        hA = np.empty((F, nj, 3, 3))
        links = []
        root_r = np.empty((F, D.l_L.size, 3))
        root_A = np.empty((F, D.l_L.size, 3, 3))
        for j in range(nj):
            r = r + A @ D.j_off[j]
            A = A @ R_joint[:, j]
            hous[:, j] = r + A @ D.h_c[j]
            hA[:, j] = A
            nodes.append(hous[:, j])
            lk = int(D.j_link[j])
            if lk < 0:
                continue
            t = self.links[lk]
            r = r + A @ D.l_off[lk]
            root_r[:, lk], root_A[:, lk] = r, A
            qe = q_e[:, t.e0:t.e0 + t.ne]
            lin = (qe[:, None, :] @ t.M)[:, 0]                                # (F, M columns)
            n_h = t.n_pts * t.ne
            qHq = (lin[:, :n_h].reshape(F, t.n_pts, t.ne) @ qe[:, :, None])[..., 0]
            rho = np.empty((F, t.n_pts, 3))
            rho[:, :, 0] = t.xi - 0.5 * qHq
            rho[:, :, 1:] = lin[:, n_h:n_h + 2 * t.n_pts].reshape(F, t.n_pts, 2)
            pts = r[:, None, :] + rho @ A.transpose(0, 2, 1)
            links.append(pts)
            nodes += [r, pts[:, -1]]
            C = _rotations(_CARDAN_TERMS, lin[:, n_h + 2 * t.n_pts:])             # (F, 3, 3, 3): Rx, Ry, Rz
            A = A @ C[:, 0] @ C[:, 1] @ C[:, 2]
            r = pts[:, -1]
        payload = r + A @ D.p_c
        ee = r + A @ D.ee_off
        nodes.append(ee)
        segments = np.stack(nodes, axis=1)[:, self.connectors]              # (F, k, 2, 3)
        points = root_r[:, self.point_link] + (root_A[:, self.point_link] @ self.point_yz3[:, :, None])[..., 0]
        return ArmFrames(links, hous, _quaternion(hA), payload, ee, segments, points)


def utilisation_rgba(u) -> tuple[float, float, float, float]:
    """Green (u = 0) -> yellow (0.5) -> red (u >= 1) for the utilisation sigma_a / sigma_D,a*; grey
    when unknown (None or not finite)."""
    if u is None or not math.isfinite(u):
        return UNKNOWN_RGBA
    x = min(max(float(u), 0.0), 1.0)
    return (min(1.0, 2.0 * x), min(1.0, 2.0 * (1.0 - x)), 0.0, 1.0)


def fatigue_utilisation(channel_names, values) -> dict[str, float]:
    """{point: sigma_a / sigma_D,a*} from a FATIGUE message's channels ``<point>.utilisation`` (the
    other channels, damage, lifetime, ..., are ignored)."""
    return {name[:-len(".utilisation")]: float(v) for name, v in zip(channel_names, values, strict=True)
            if name.endswith(".utilisation")}


# --- markers --------------------------------------------------------------------------------------

@dataclass
class Marker:
    """The fields of a visualization_msgs/Marker flexrobot sets (action ADD, lifetime 0 = forever)."""

    ns: str
    id: int
    type: int
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    orientation: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))   # x y z w
    scale: tuple = (1.0, 1.0, 1.0)
    color: tuple = (1.0, 1.0, 1.0, 1.0)
    points: np.ndarray | None = None        # (n, 3)
    colors: np.ndarray | None = None        # (n, 4) float32 RGBA


def _markers(geom: ArmGeometry, s: MarkerSettings, fr: ArmFrames, i: int, desired: np.ndarray,
             actual: np.ndarray, point_rgba: np.ndarray) -> list[Marker]:
    """The markers of frame i of fr; desired, actual: (path_points, 3) end-effector paths."""
    out = [Marker(s.links_ns, k, LINE_STRIP, scale=(float(geom.link_width_m[k]), 0.0, 0.0), color=LINK_RGBA,
                  points=fr.links[k][i]) for k in range(len(fr.links))]
    out.append(Marker("skeleton", 0, LINE_LIST, scale=(SKELETON_WIDTH_M, 0.0, 0.0), color=SKELETON_RGBA,
                      points=fr.segments[i].reshape(-1, 3)))
    out += [Marker("housings", j, CUBE, position=fr.housings[i, j], orientation=fr.housing_quat[i, j],
                   scale=(HOUSING_SIZE_M,) * 3, color=HOUSING_RGBA) for j in range(fr.housings.shape[1])]
    out.append(Marker("payload", 0, SPHERE, position=fr.payload[i], scale=(PAYLOAD_SIZE_M,) * 3, color=PAYLOAD_RGBA))
    out.append(Marker("ee_desired_path", 0, LINE_STRIP, scale=(PATH_WIDTH_M, 0.0, 0.0), color=DESIRED_RGBA,
                      points=desired))
    out.append(Marker("ee_actual_path", 0, LINE_STRIP, scale=(PATH_WIDTH_M, 0.0, 0.0), color=ACTUAL_RGBA,
                      points=actual))
    if fr.points.shape[1]:
        out.append(Marker("critical_points", 0, SPHERE_LIST, scale=(POINT_SIZE_M,) * 3, color=UNKNOWN_RGBA,
                          points=fr.points[i], colors=point_rgba))
    return out


def arm_markers(geom: ArmGeometry, settings: MarkerSettings, q_A, q_e, *, ee_desired=None, ee_actual=None,
                utilisation: dict | None = None) -> list[Marker]:
    """The markers of one sample: link angles q_A (nj,), elastic coordinates q_e (ne,) (true values,
    exaggerated here), end-effector paths so far ((n, 3) each, default: none drawn), utilisation per
    stress point name (default: unknown, grey)."""
    fr = geom.frames(np.asarray(q_A, float)[None], settings.exaggeration * np.asarray(q_e, float)[None])
    rgba = np.array([utilisation_rgba((utilisation or {}).get(p)) for p in geom.point_names], np.float32)
    empty = np.repeat(fr.ee[:1], 2, axis=0)
    return _markers(geom, settings, fr, 0, empty if ee_desired is None else np.asarray(ee_desired, float),
                    empty if ee_actual is None else np.asarray(ee_actual, float), rgba.reshape(-1, 4))


# --- CDR -------------------------------------------------------------------------------------------

class _Slots:
    """Byte offsets (from the CDR alignment origin) of the per-frame values of a MarkerArray."""

    def __init__(self):
        self.stamps: list[int] = []         # sec word of each header.stamp
        self.f64: list[tuple[int, int]] = []     # (offset, count) of pose and points doubles
        self.f32: list[tuple[int, int]] = []     # (offset, count) of colors floats


def _encode_marker(w: cdr.CdrWriter, m: Marker, frame_id: str, slots: _Slots) -> None:
    """One visualization_msgs/Marker (Jazzy field order) into w, noting the per-frame slots."""
    w.align(4)
    slots.stamps.append(w.pos)
    w.header(0, frame_id)
    w.string(m.ns)
    w.align(4)
    w.buf += struct.pack("<iii", int(m.id), int(m.type), 0)          # id, type, action ADD
    w.align(8)
    slots.f64.append((w.pos, 7))
    w.buf += np.concatenate([m.position, m.orientation]).astype("<f8").tobytes()
    w.buf += np.asarray(m.scale, "<f8").tobytes()
    w.buf += np.asarray(m.color, "<f4").tobytes()
    w.time(0)                                                          # lifetime 0: forever
    w.u8(0)                                                            # frame_locked
    pts = np.zeros((0, 3)) if m.points is None else np.asarray(m.points, float).reshape(-1, 3)
    w.u32(pts.shape[0])
    if pts.shape[0]:
        w.align(8)
        slots.f64.append((w.pos, pts.size))
        w.buf += pts.astype("<f8").tobytes()
    cols = np.zeros((0, 4)) if m.colors is None else np.asarray(m.colors, float).reshape(-1, 4)
    w.u32(cols.shape[0])
    if cols.shape[0]:
        slots.f32.append((w.pos, cols.size))
        w.buf += cols.astype("<f4").tobytes()
    w.string("")                            # texture_resource
    w.header(0, "")                         # texture: sensor_msgs/CompressedImage
    w.string("")
    w.u32(0)
    w.u32(0)                                # uv_coordinates
    w.string("")                            # text
    w.string("")                            # mesh_resource
    w.string("")                            # mesh_file.filename
    w.u32(0)                                # mesh_file.data
    w.u8(0)                                 # mesh_use_embedded_materials


def encode_marker_array(markers: list[Marker], stamp_ns: int, frame_id: str) -> bytes:
    """CDR of a visualization_msgs/MarkerArray (every marker stamped stamp_ns in frame_id)."""
    return MarkerTemplate(markers, frame_id).encode([stamp_ns], [_values(markers)], [_colors(markers)])[0]


def _values(markers) -> np.ndarray:
    parts = []
    for m in markers:
        parts.append(np.concatenate([m.position, m.orientation]))
        if m.points is not None and np.size(m.points):
            parts.append(np.asarray(m.points, float).ravel())
    return np.concatenate(parts)


def _colors(markers) -> np.ndarray:
    parts = [np.asarray(m.colors, float).ravel() for m in markers if m.colors is not None and np.size(m.colors)]
    return np.concatenate(parts) if parts else np.zeros(0)


class MarkerTemplate:
    """The CDR bytes of a MarkerArray of a fixed layout, with the per-frame values (stamps, poses,
    points, per-point colours) scattered in by index: encode() costs O(1) Python steps per frame."""

    def __init__(self, markers: list[Marker], frame_id: str):
        w = cdr.CdrWriter()
        slots = _Slots()
        w.u32(len(markers))
        for m in markers:
            _encode_marker(w, m, frame_id, slots)
        body = w.bytes()[4:]
        self.n_bytes = len(body)
        self.blank = np.zeros(8 + -(-len(body) // 8) * 8, dtype=np.uint8)     # body from byte 8: 8-aligned
        self.blank[4:8] = np.frombuffer(cdr.ENCAPSULATION, np.uint8)
        self.blank[8:8 + len(body)] = np.frombuffer(body, np.uint8)
        self.idx64 = np.concatenate([np.arange(o // 8, o // 8 + n) for o, n in slots.f64])
        self.idx32 = (np.concatenate([np.arange(o // 4, o // 4 + n) for o, n in slots.f32]) if slots.f32
                      else np.zeros(0, np.int64))
        self.stamp_words = np.array(slots.stamps, dtype=np.int64) // 4

    def encode(self, stamps_ns, values, colors) -> list[bytes]:
        """Frames: stamps (F,), values (F, V) in _values order, colors (F or 1, C) in _colors order."""
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        F = stamps.size
        raw = np.tile(self.blank, (F, 1))
        body = raw[:, 8:]
        body.view("<f8")[:, self.idx64] = np.asarray(values, dtype=float).reshape(F, -1)
        if self.idx32.size:
            body.view("<f4")[:, self.idx32] = np.asarray(colors, dtype=np.float32).reshape(-1, self.idx32.size)
        sec, nsec = np.divmod(stamps, 1_000_000_000)
        words = body.view("<u4")
        words[:, self.stamp_words] = sec.astype("<i4").view("<u4")[:, None]
        words[:, self.stamp_words + 1] = nsec.astype("<u4")[:, None]
        return [raw[f, 4:8 + self.n_bytes].tobytes() for f in range(F)]


# --- the stream -----------------------------------------------------------------------------------

class MarkerStream:
    """Stateful: the display frames of one run's consecutive samples, at settings.rate_hz of sim time
    (the first sample at or after each multiple of 1 / rate_hz), as (t_ns, MarkerArray CDR bytes)."""

    def __init__(self, geometry: ArmGeometry, settings: MarkerSettings):
        self.geom, self.settings = geometry, settings
        self.last_slot: int | None = None
        self.path_des: np.ndarray | None = None     # (path_points, 3) the last frames' end effector
        self.path_act: np.ndarray | None = None
        self.template: MarkerTemplate | None = None
        self.point_rgba = np.array([UNKNOWN_RGBA] * len(geometry.point_names), np.float32).reshape(-1, 4)
        self.frames_out = 0

    @classmethod
    def for_robot(cls, robot, settings: MarkerSettings, model=None) -> MarkerStream:
        return cls(ArmGeometry.of(robot, build_model(robot) if model is None else model), settings)

    @classmethod
    def for_run(cls, robot_yaml: str, settings: MarkerSettings) -> MarkerStream:
        """From a run's robot description (SimResult.robot_yaml, META_RUN robot_yaml): what sim_node
        and write_run_mcap both use, so that their frames agree byte for byte."""
        return cls.for_robot(parse_robot(parse_yaml(robot_yaml)), settings)

    def set_utilisation(self, utilisation: dict) -> None:
        """Colour the critical points: utilisation per point name (missing: unchanged)."""
        for i, p in enumerate(self.geom.point_names):
            if p in utilisation:
                self.point_rgba[i] = utilisation_rgba(utilisation[p])

    def select(self, t_ns: np.ndarray) -> np.ndarray:
        """Indices of the display samples among t_ns (continuing the previous calls)."""
        slot = np.floor(np.asarray(t_ns, dtype=np.int64) * (self.settings.rate_hz / 1e9) + 1e-6).astype(np.int64)
        first = np.flatnonzero(np.concatenate(([True], slot[1:] != slot[:-1]))) if slot.size else slot
        if self.last_slot is not None:
            first = first[slot[first] > self.last_slot]
        if first.size:
            self.last_slot = int(slot[first[-1]])
        return first

    def frames(self, t_ns, q_A, q_e, ee_desired, ee_actual) -> list[tuple[int, bytes]]:
        """The frames among these samples (arrays (n, ...) of one run, continuing the last call)."""
        if self.settings.rate_hz <= 0:
            return []
        idx = self.select(t_ns)
        if idx.size == 0:
            return []
        q_A, q_e = np.asarray(q_A, float)[idx], np.asarray(q_e, float)[idx]
        des, act = np.asarray(ee_desired, float)[idx], np.asarray(ee_actual, float)[idx]
        N = int(self.settings.path_points)
        if self.path_des is None:                  # before N frames: the path starts at the first one
            self.path_des, self.path_act = np.repeat(des[:1], N, axis=0), np.repeat(act[:1], N, axis=0)
        hist_d = np.concatenate([self.path_des, des])
        hist_a = np.concatenate([self.path_act, act])
        window = np.arange(1, N + 1) + np.arange(idx.size)[:, None]             # frame f: rows f+1 .. f+N
        win_d, win_a = hist_d[window], hist_a[window]                             # (F, N, 3)
        self.path_des, self.path_act = hist_d[-N:], hist_a[-N:]
        fr = self.geom.frames(q_A, self.settings.exaggeration * q_e)
        if self.template is None:
            self.template = MarkerTemplate(_markers(self.geom, self.settings, fr, 0, win_d[0], win_a[0],
                                                    self.point_rgba), self.settings.frame_id)
        F = idx.size
        ident = np.zeros((F, 7))                   # pose of the point markers: origin, no rotation
        ident[:, 6] = 1.0
        cols = []                                  # in _values order: per marker pose, then points
        for pts in fr.links:
            cols += [ident, pts.reshape(F, -1)]
        cols += [ident, fr.segments.reshape(F, -1)]
        cols.append(np.concatenate([fr.housings, fr.housing_quat], axis=2).reshape(F, -1))   # one pose each
        cols.append(np.concatenate([fr.payload, ident[:, 3:]], axis=1))
        cols += [ident, win_d.reshape(F, -1), ident, win_a.reshape(F, -1)]
        if fr.points.shape[1]:
            cols += [ident, fr.points.reshape(F, -1)]
        t_sel = np.asarray(t_ns, dtype=np.int64)[idx]
        data = self.template.encode(t_sel, np.concatenate(cols, axis=1), self.point_rgba.reshape(1, -1))
        self.frames_out += F
        return list(zip(t_sel.tolist(), data, strict=True))

