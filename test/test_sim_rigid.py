"""Very stiff links and gears reproduce the rigid robot: the elastic simulation against an
independent rigid-body model of the same arm (Lagrange's equations by finite differences of the
forward kinematics), same PD control, same trajectory."""


import numpy as np
import yaml
from helpers import RigidArm, default_spec
from scipy.integrate import solve_ivp

from flexrobot_sim.robot import parse_robot
from flexrobot_sim.simulate import simulate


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
