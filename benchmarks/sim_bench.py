"""Simulator performance, side by side in one run (issue 4):

1. the default robot over its whole representative trajectory with the generalized-alpha fast path:
   wall time and real-time factor on one core;
2. the same model and control integrated by scipy's solve_ivp(method='Radau', rtol=1e-8): its wall
   time, the speed ratio, and the differences of the results (end-effector path, J_osc, root
   stresses, Ritz coordinates);
3. how the cost grows with the shape functions per link and with the number of elastic links
   (time per equations-of-motion evaluation and per simulated second).

Usage: python benchmarks/sim_bench.py [--quick] [--no-radau]
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")     # one core: no BLAS threads either
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import copy  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from flexrobot_sim.dynamics.integrate import radau_reference  # noqa: E402
from flexrobot_sim.dynamics.model import build_model, mass_and_rhs  # noqa: E402
from flexrobot_sim.dynamics.stress import root_loads_series, stresses  # noqa: E402
from flexrobot_sim.robot import load_robot, parse_robot  # noqa: E402
from flexrobot_sim.simulate import Simulator, simulate  # noqa: E402


def best_of(fn, repeat=3):
    best = np.inf
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


@njit(cache=True)
def _eom_loop(q, dq, tau, D, n):
    s = 0.0
    for _ in range(n):
        M, rhs = mass_and_rhs(q, dq, tau, D)
        s += M[0, 0] + rhs[0]
    return s


def eom_time_us(robot, n=2000):
    D = build_model(robot).data
    rng = np.random.default_rng(0)
    q = rng.normal(0, 0.01, D.n)
    dq = rng.normal(0, 0.1, D.n)
    tau = np.zeros(D.nj)
    _eom_loop(q, dq, tau, D, 1)
    t, _ = best_of(lambda: _eom_loop(q, dq, tau, D, n))
    return t / n * 1e6


def chain_robot(n_links: int, shapes=(3, 3, 2)) -> object:
    """A base joint plus n_links elastic arms (joint about -y + hollow-square aluminium link)."""
    base = load_robot().spec
    spec = copy.deepcopy(base)
    j_base, j_sh, j_el = spec["joints"]
    link = spec["links"][0]
    joints = [j_base]
    links = []
    L = 1.6 / n_links
    for i in range(n_links):
        j = copy.deepcopy(j_sh if i == 0 else j_el)
        j["name"] = f"arm{i + 1}"
        joints.append(j)
        lk = copy.deepcopy(link)
        lk["joint"] = j["name"]
        lk["length"] = L
        links.append(lk)
    spec["joints"] = joints
    spec["links"] = links
    wp = [[0.0] + [0.1] * n_links, [1.0] + [0.3] * n_links]
    spec["trajectory"] = {"waypoints": wp, "v_max": 2.0, "a_max": 8.0, "j_max": 80.0, "dwell": 0.3}
    spec["simulation"]["shape_functions"] = {"kind": "poly", "v": shapes[0], "w": shapes[1], "theta": shapes[2]}
    return parse_robot(spec)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the scaling table's larger cases")
    ap.add_argument("--no-radau", action="store_true", help="skip the Radau reference (slow)")
    args = ap.parse_args()

    robot = load_robot()
    simulate(robot)                         # compile (numba cache) and warm up
    wall, res = best_of(lambda: simulate(robot))
    t_sim = float(res.t_s[-1])
    sim = Simulator(robot)
    sim.initial_state()
    t_int, _ = best_of(lambda: Simulator(robot).advance(sim.n_total))
    print("== default robot, whole representative trajectory (generalized-alpha, 1 kHz, one core)")
    print(f"simulated {t_sim:.3f} s ({res.t_s.size} samples, {res.q_e.shape[1]} Ritz coordinates)")
    print(f"  simulate():           {wall * 1e3:8.1f} ms wall   {t_sim / wall:7.1f}x real time")
    print(f"  integration only:     {t_int * 1e3:8.1f} ms wall   {t_sim / t_int:7.1f}x real time")
    print(f"  J_osc = {res.J_osc_m * 1e3:.3f} mm, mass = {res.mass_kg:.3f} kg")

    if not args.no_radau:
        print("\n== same model, scipy solve_ivp(method='Radau', rtol=1e-8, atol=1e-11), structured Jacobian")
        t0 = time.perf_counter()
        Q, V, nfev, njev = radau_reference(sim, res.t_s, rtol=1e-8)
        t_radau = time.perf_counter() - t0
        model = sim.model
        ee_ref = model.end_effector_series(Q)
        # Radau's accelerations for the stress recovery: from the equations of motion at its states
        acc = np.array([_acc(sim, t, q, v) for t, q, v in zip(res.t_s, Q, V, strict=True)])
        loads = root_loads_series(np.ascontiguousarray(Q), np.ascontiguousarray(V), acc, model.data)[0]
        _, sig_ref, tau_ref, _ = stresses(robot, loads)
        josc_ref = np.linalg.norm(res.ee_desired_m - ee_ref, axis=1).max()
        nj = model.nj
        qe_ref = Q[:, 2 * nj:]
        print(f"  Radau:                {t_radau * 1e3:8.1f} ms wall   {t_sim / t_radau:7.2f}x real time "
              f"({nfev} f-evaluations, {njev} Jacobians)")
        print(f"  speed ratio generalized-alpha / Radau: {t_radau / wall:.0f}x")
        print(f"  max |EE difference|      {np.abs(res.ee_actual_m - ee_ref).max() * 1e3:10.4f} mm"
              f"   (J_osc {josc_ref * 1e3:.4f} mm vs {res.J_osc_m * 1e3:.4f} mm, "
              f"rel. {abs(josc_ref - res.J_osc_m) / josc_ref:.1e})")
        smax = np.abs(sig_ref).max()
        print(f"  max |sigma difference|   {np.abs(res.sigma_pa - sig_ref).max() / 1e6:10.4f} MPa"
              f"   (of peak {smax / 1e6:.2f} MPa, rel. {np.abs(res.sigma_pa - sig_ref).max() / smax:.1e})")
        print(f"  max |tau difference|     {np.abs(res.tau_pa - tau_ref).max() / 1e6:10.4f} MPa"
              f"   (of peak {np.abs(tau_ref).max() / 1e6:.2f} MPa)")
        print(f"  max |q_e difference| / max |q_e|  {np.abs(res.q_e - qe_ref).max() / np.abs(qe_ref).max():.1e}")

    print("\n== cost growth: shape functions per link (default robot, 2 links)")
    print(f"  {'v,w,theta':>10} {'n_q':>4} {'EOM us':>8} {'sim ms/s':>9} {'x RT':>7}")
    for shapes in ((1, 1, 1), (2, 2, 1), (3, 3, 2), (4, 4, 3), (6, 6, 4))[: 4 if args.quick else 5]:
        r = load_robot(overrides={"simulation.shape_functions.v": shapes[0], "simulation.shape_functions.w": shapes[1],
                                  "simulation.shape_functions.theta": shapes[2]})
        _row(r, ",".join(map(str, shapes)))
    print("\n== cost growth: number of elastic links (shapes 3,3,2 per link, 1.6 m arm)")
    print(f"  {'links':>10} {'n_q':>4} {'EOM us':>8} {'sim ms/s':>9} {'x RT':>7}")
    for nl in (1, 2, 3, 4, 6)[: 4 if args.quick else 5]:
        _row(chain_robot(nl), str(nl))


def _acc(sim, t, q, v):
    from flexrobot_sim.dynamics.control import feedforward
    from flexrobot_sim.dynamics.integrate import first_order_rhs

    g = sim.gains
    qd, dqd, ddqd = (x[0] for x in sim.desired(np.array([t])))
    ff = feedforward(sim.model, g, qd[None, :])[0]
    return first_order_rhs(np.r_[q, v], qd, dqd, ddqd, ff, g.kp, g.kd, g.tau_max, sim.presc, sim.model.data)[q.size:]


def _row(robot, label):
    us = eom_time_us(robot)
    simulate(robot)
    wall, res = best_of(lambda: simulate(robot), repeat=2)
    t_sim = float(res.t_s[-1])
    n = res.q_M_rad.shape[1] * 2 + res.q_e.shape[1]
    print(f"  {label:>10} {n:>4} {us:>8.1f} {wall / t_sim * 1e3:>9.1f} {t_sim / wall:>7.1f}")


if __name__ == "__main__":
    main()
