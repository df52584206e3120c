"""Very stiff links and gears reproduce the rigid robot: the elastic simulation against an
independent rigid-body model of the same arm (Lagrange's equations by finite differences of the
forward kinematics), same PD control, same trajectory."""

import math

import numpy as np
import yaml
from scipy.integrate import solve_ivp
from test_sim_support import default_spec

from flexrobot_sim.robot import parse_robot
from flexrobot_sim.simulate import simulate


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


def test_stiff_links_and_gears_follow_the_rigid_robot(tmp_path):
    mats = yaml.safe_load(open(default_spec_materials()))
    stiff = dict(mats["materials"]["S355"])
    stiff["E"] = 210e9 * 1e4
    stiff["G"] = 81e9 * 1e4
    mats["materials"]["Stiff"] = stiff
    mfile = tmp_path / "materials.yaml"
    mfile.write_text(yaml.safe_dump(mats))
    spec = default_spec()
    spec["materials_file"] = str(mfile)
    for lk in spec["links"]:
        lk["material"] = "Stiff"
    for j in spec["joints"]:
        j["gearbox"]["stiffness"] = 1e9
        j["gearbox"]["damping"] = 1e3
    spec["simulation"]["static_start"] = False
    robot = parse_robot(spec)
    res = simulate(robot, rate_hz=500.0)

    rigid = RigidArm(robot)
    kp = np.array([j.kp_nm_rad for j in robot.joints])
    kd = np.array([j.kd_nms_rad for j in robot.joints])
    tmax = np.array([j.gearbox.torque_max_nm for j in robot.joints])
    traj = robot.trajectory()
    nj = len(robot.joints)

    def f(t, y):
        q, dq = y[:nj], y[nj:]
        qd, dqd, _ = traj.sample(t)
        tau = np.clip(kp * (qd - q) + kd * (dqd - dq) + rigid.gravity(qd), -tmax, tmax)
        return np.r_[dq, rigid.accelerations(q, dq, tau)]

    t_end = 1.2     # the first move and part of the dwell
    keep = res.t_s <= t_end
    q0 = traj.sample(0.0)[0]
    sol = solve_ivp(f, (0.0, t_end), np.r_[q0, np.zeros(nj)], method="RK45", rtol=1e-8, atol=1e-10,
                    t_eval=res.t_s[keep])
    assert sol.success
    q_rigid = sol.y[:nj].T
    moved = np.abs(q_rigid - q0).max()
    assert moved > 0.3                                       # the arm really moves
    lag = np.abs(q_rigid - traj.sample(res.t_s[keep])[0]).max()
    assert lag > 1e-3                                        # and PD tracking errors are visible
    dev = np.abs(res.q_A_rad[keep] - q_rigid).max()
    assert dev < 2e-3 * lag
    ee_rigid = np.array([rigid.bodies(q)[1] for q in q_rigid[::25]])
    assert np.abs(res.ee_actual_m[keep][::25] - ee_rigid).max() < 1e-5


def default_spec_materials():
    from flexrobot_fatigue.material import default_materials_path

    return default_materials_path()
