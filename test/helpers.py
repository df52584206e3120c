"""Helpers shared by several test files (no tests here): robot descriptions of the closed-form
cases, a rigid-body reference arm, synthetic stress series and stress MCAP files."""

import copy
import math
import sqlite3
import sys
from pathlib import Path

import numpy as np
from mcap_ros2.writer import Writer

from flexrobot_common import topics
from flexrobot_fatigue.replay import STRESS_TYPE
from flexrobot_sim.robot import load_robot

S355 = dict(E=210e9, G=81e9, rho=7850.0)


def single_link_spec(*, n_v=4, n_w=4, n_t=3, L=0.6, a=0.035, t=0.004, prescribed=True, gravity=(0, 0, 0),
                     payload=0.0, pcog=(0, 0, 0), pinertia=(0, 0, 0), axis=(0, -1, 0), stiffening=True,
                     torsion="bredt", damping=0.0, waypoints=((0.0,), (0.0,)), v_max=1.0, a_max=1.0,
                     j_max=1.0, dwell=0.5, kind="poly"):
    """One joint (driven kinematically by default) carrying one S355 hollow-square link along x."""
    return {
        "name": "single-link", "gravity": list(gravity),
        "joints": [{"name": "root", "axis": list(axis), "prescribed": prescribed,
                    "gearbox": {"ratio": 1.0, "stiffness": 1e6, "damping": 0.0, "rotor_inertia": 1.0,
                                "torque_max": 1e9},
                    "housing": {"mass": 0.0}, "limits": {"q_min": -1e4, "q_max": 1e4}}],
        "links": [{"joint": "root", "length": L, "material": "S355",
                   "section": {"profile": "hollow_square", "a": a, "t": t, "torsion": torsion}}],
        "payload": {"mass": payload, "cog": list(pcog), "inertia": list(pinertia)},
        "trajectory": {"waypoints": [list(w) for w in waypoints], "v_max": v_max, "a_max": a_max,
                       "j_max": j_max, "dwell": dwell},
        "simulation": {"shape_functions": {"kind": kind, "v": n_v, "w": n_w, "theta": n_t},
                       "geometric_stiffening": stiffening, "structural_damping": damping},
    }


def default_spec() -> dict:
    """The shipped robot description as a mapping (to edit in tests)."""
    return copy.deepcopy(load_robot().spec)


def tube(a=0.035, t=0.004):
    A = a * a - (a - 2 * t) ** 2
    I = (a**4 - (a - 2 * t) ** 4) / 12
    return A, I


BETA_L = np.array([1.8751041, 4.6940911, 7.8547574])


def _rot(axis, angle):
    x, y, z = axis
    c, s, C = math.cos(angle), math.sin(angle), 1 - math.cos(angle)
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


class RigidArm:
    """Rigid serial arm from a Robot: housings, uniform links (thin rod + polar inertia), payload."""

    def __init__(self, robot):
        self.r = robot
        self.links = {lk.joint: lk for lk in robot.links}

    def bodies(self, q):
        """[(mass, COG, R, inertia in body frame)] and the end-effector point."""
        out = []
        p = np.zeros(3)
        R = np.eye(3)
        for j, jt in enumerate(self.r.joints):
            p = p + R @ jt.offset_m
            R = R @ jt.rotation @ _rot(jt.axis, q[j])
            h = jt.housing
            out.append((h.mass_kg, p + R @ h.cog_m, R, h.inertia_kgm2))
            if j in self.links:
                lk = self.links[j]
                s, rho, Ln = lk.section, lk.material.density_kg_m3, lk.length_m
                m = rho * s.area_m2 * Ln
                inertia = np.diag([rho * (s.I_y_m4 + s.I_z_m4) * Ln, m * Ln**2 / 12, m * Ln**2 / 12])
                p = p + R @ lk.offset_m
                out.append((m, p + R @ np.array([Ln / 2, 0, 0]), R, inertia))
                p = p + R @ np.array([Ln, 0, 0])
        pl = self.r.payload
        out.append((pl.mass_kg, p + R @ pl.cog_m, R, pl.inertia_kgm2))
        return out, p + R @ self.r.ee_offset_m

    def mass_matrix(self, q, eps=1e-6):
        nj = len(q)
        M = np.diag([j.gearbox.reflected_inertia_kgm2 for j in self.r.joints])
        base, _ = self.bodies(q)
        plus = [self.bodies(q + eps * np.eye(nj)[i])[0] for i in range(nj)]
        minus = [self.bodies(q - eps * np.eye(nj)[i])[0] for i in range(nj)]
        for b, (m, _c, R, I) in enumerate(base):
            JT = np.stack([(plus[i][b][1] - minus[i][b][1]) / (2 * eps) for i in range(nj)], axis=1)
            JR = []
            for i in range(nj):
                W = (plus[i][b][2] - minus[i][b][2]) / (2 * eps) @ R.T      # dR/dq R^T = skew(w)
                JR.append([W[2, 1], W[0, 2], W[1, 0]])
            JR = np.array(JR).T
            M += m * JT.T @ JT + JR.T @ (R @ I @ R.T) @ JR
        return M

    def potential(self, q):
        return -sum(m * (self.r.gravity_m_s2 @ c) for m, c, _, _ in self.bodies(q)[0])

    def gravity(self, q, eps=1e-6):
        return np.array([(self.potential(q + eps * e) - self.potential(q - eps * e)) / (2 * eps)
                         for e in np.eye(len(q))])

    def accelerations(self, q, dq, tau, eps=1e-5):
        nj = len(q)
        M = self.mass_matrix(q)
        dMs = [(self.mass_matrix(q + eps * e) - self.mass_matrix(q - eps * e)) / (2 * eps) for e in np.eye(nj)]
        c = sum(dMs[i] * dq[i] for i in range(nj)) @ dq - 0.5 * np.array([dq @ dM @ dq for dM in dMs])
        return np.linalg.solve(M, tau - c - self.gravity(q))


def stress_series(n=600, points=("link1.root.c1", "link1.root.c2"), seed=3):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1_000_000
    base = np.sin(2 * np.pi * 3 * t * 1e-9)[:, None]
    sigma = 8e7 * base * np.array([1.0, 0.6])[: len(points)] + 1e6 * rng.standard_normal((n, len(points)))
    tau = 2e7 * np.cos(2 * np.pi * 5 * t * 1e-9)[:, None] * np.ones(len(points))
    return list(points), t, sigma, tau


SHARE = Path(sys.prefix) / "share"


_DEPENDENCIES = (("std_msgs", "Header"), ("builtin_interfaces", "Time"),
                 ("trajectory_msgs", "JointTrajectoryPoint"), ("builtin_interfaces", "Duration"))


def _msg(pkg: str, name: str) -> str:
    return (SHARE / pkg / "msg" / f"{name}.msg").read_text()


def joint_trajectory_definition() -> str:
    """rosbag2's concatenated ros2msg text: the main definition, then per dependency a line of 80 '=',
    'MSG: pkg/Type' and its definition."""
    parts = [_msg("trajectory_msgs", "JointTrajectory")]
    for pkg, name in _DEPENDENCIES:
        parts.append("=" * 80 + f"\nMSG: {pkg}/{name}\n" + _msg(pkg, name))
    return "\n".join(parts)


def _time(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def write_stress_mcap(path, t_ns, sigma_pa, tau_pa, point_names, materials=None, batch=50,
                      extra_topic=False, chunk_size=4096, irregular=False):
    """Write a stress stream as the contract says: one JointTrajectory per batch of samples,
    header.stamp = first sample, time_from_start = offsets, positions = <point>.sigma, <point>.tau."""
    sigma_pa = np.asarray(sigma_pa, dtype=float).reshape(len(t_ns), -1)
    tau_pa = np.asarray(tau_pa, dtype=float).reshape(len(t_ns), -1)
    names = topics.stress_channels(point_names)
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size)
        schema = w.register_msgdef(STRESS_TYPE, joint_trajectory_definition())
        if extra_topic:
            header_schema = w.register_msgdef("std_msgs/msg/Header", _msg("std_msgs", "Header") + "\n" + "=" * 80
                                              + "\nMSG: builtin_interfaces/Time\n" + _msg("builtin_interfaces", "Time"))
        for start in range(0, len(t_ns), batch):
            stamp = int(t_ns[start])
            points = []
            for i in range(start, min(start + batch, len(t_ns))):
                row = []
                for j in range(len(point_names)):
                    row += [float(sigma_pa[i, j]), float(tau_pa[i, j])]
                vel = [0.0] * len(row) if irregular and i == start else []   # points of unequal layout
                points.append({"positions": row, "velocities": vel, "accelerations": [], "effort": [],
                               "time_from_start": _time(int(t_ns[i]) - stamp)})
            msg = {"header": {"stamp": _time(stamp), "frame_id": ""}, "joint_names": names, "points": points}
            w.write_message(topics.STRESS, schema, msg, log_time=stamp, publish_time=stamp)
            if extra_topic:
                w.write_message(topics.TASK_CYCLE, header_schema, {"stamp": _time(stamp), "frame_id": "0"},
                                log_time=stamp)
        if materials:
            w.add_metadata(topics.META_POINTS, dict(materials))
        w.finish()


def write_string_mcap(path, topic="/chatter", data="hi"):
    """An MCAP file of one std_msgs/msg/String message on `topic` (not a stress recording)."""
    with open(path, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef("std_msgs/msg/String", "string data\n")
        w.write_message(topic, schema, {"data": data}, log_time=1)
        w.finish()


# --- reading recordings back ---------------------------------------------------------------------


def committed_configs(out: Path, timeout_s: float = 5.0) -> int:
    """Configurations (or trials) committed to out/study.sqlite so far, read-only; 0 while the
    store does not exist yet or is locked longer than timeout_s."""
    try:
        con = sqlite3.connect(f"file:{out / 'study.sqlite'}?mode=ro", uri=True, timeout=timeout_s)
        try:
            return con.execute("SELECT count(*) FROM configs").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0
