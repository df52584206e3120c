"""Forward dynamics of elastic chains: the O(n) subsystem recursion (flexrobot_sim.dynamics.subsystem_dynamics)
against the direct form M(q) ddq = rhs (flexrobot_sim.dynamics.model), side by side in one run.

    .venv/bin/python benchmarks/dynamics_bench.py [--links 1,2,3,5,10,20] [--shapes 3,3,2]

Chains of n subsystems (motor-gearbox unit + elastic link, example_robots.elastic_chain, shape
functions (v, w, theta) per link).  Prints, per chain: the time of one forward-dynamics evaluation
ddq(q, dq, tau) (called from compiled code, best of several repeats, so the ~10 us Python dispatch of
the ModelData is not in it), the ratio direct / recursive, the recursion's time per link, the local
growth exponent d log t / d log n of both, the agreement of the two ddq, and the time of one step of
the generalized-alpha integrator with each path (simulate.py's stepper and subsystem_dynamics'),
then the crossover points.  The direct form's M = B^T B and solve run in (multi-threaded) OpenBLAS;
set OPENBLAS_NUM_THREADS=1 to compare single-threaded (on a busy machine the threaded one is slower).
"""

import argparse
import math
import os
import time

import numpy as np
from numba import njit

from flexrobot_sim import example_robots
from flexrobot_sim.dynamics import integrate
from flexrobot_sim.dynamics import model as direct
from flexrobot_sim.dynamics import subsystem_dynamics as sd
from flexrobot_sim.dynamics.control import feedforward
from flexrobot_sim.dynamics.solver_interface import Reference, StepState
from flexrobot_sim.simulate import Simulator


@njit(cache=True)
def _loop(q, dq, tau, D, recursive, W, n):
    """n evaluations of the recursive or the direct forward dynamics, compiled (no Python dispatch
    timed); one top-level function, not a closure per path: numba caches closures under a
    per-process key, so those would compile again in every run.  W: the recursion's workspace,
    allocated once, as the recursive stepper does."""
    s = 0.0
    nj = D.nj
    zeros = np.zeros(nj)
    free = np.zeros(nj, np.bool_)
    y_p = np.zeros(D.n)
    y = np.zeros(D.n)
    S_el = np.zeros_like(D.K_el)
    for _ in range(n):      # the bodies of the two Python-level accelerations(), compiled here
        if recursive:
            Q = sd.generalized_forces(q, dq, tau, D)
            sd.subsystem_solve_into(q, dq, D, Q, D.rotor.copy(), zeros, zeros, S_el, free, y_p, W, y)
            s += y[0]
        else:
            M, rhs = direct.mass_and_rhs(q, dq, tau, D)
            s += np.linalg.solve(M, rhs)[0]
    return s


def best_time(fn, args, budget_s=0.3, repeats=7) -> float:
    """Best time of one call of fn(*args, n) / n over `repeats` batches of about budget_s/repeats."""
    fn(*args, 1)
    t0 = time.perf_counter()
    fn(*args, 3)
    one = max((time.perf_counter() - t0) / 3, 1e-7)
    n = max(1, int(budget_s / repeats / one))
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args, n)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def state(model, rng):
    D = model.data
    nj = D.nj
    q = np.zeros(D.n)
    dq = np.zeros(D.n)
    q[:2 * nj] = rng.uniform(-1.0, 1.0, 2 * nj)
    dq[:2 * nj] = rng.uniform(-2.0, 2.0, 2 * nj)
    q[2 * nj:] = rng.uniform(-1e-3, 1e-3, D.n - 2 * nj)
    dq[2 * nj:] = rng.uniform(-1e-2, 1e-2, D.n - 2 * nj)
    return q, dq, rng.uniform(-20.0, 20.0, nj)


def step_time(robot, run, budget_s=0.5) -> float:
    """Seconds per integrator step of `run` (integrate.genalpha_run's named interface) on the robot's load case."""
    sim = Simulator(robot, cycles=1)
    q, v, a, acc = sim.initial_state()
    g = sim.gains
    D = sim.model.data
    x0 = StepState(q=q, v=v, a=a, acc=acc)
    settings = sim.settings._replace(out_every=1)

    def go(nsteps):
        t = (np.arange(nsteps) + 1) * sim.h
        QD, DQD, DDQD = sim.desired(t)
        FF = feedforward(sim.model, g, QD)
        t0 = time.perf_counter()
        ref = Reference(q_d=QD, dq_d=DQD, ddq_d=DDQD, tau_ff=FF, prescribed=sim.presc)
        out = run(D, x0, ref, g.controller(), sim.tangent, settings)
        dt = time.perf_counter() - t0
        if out.status != integrate.OK:
            raise RuntimeError(f"stepper failed with status {out.status}")
        return dt

    go(2)
    one = go(5) / 5
    n = int(min(max(10, budget_s / one), 2000))
    return min(go(n) for _ in range(3)) / n


def slope(t, n, i) -> str:
    if i == 0:
        return "   -"
    return f"{math.log(t[i] / t[i - 1]) / math.log(n[i] / n[i - 1]):4.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--links", default="1,2,3,5,10,20", help="comma-separated chain lengths")
    ap.add_argument("--shapes", default="3,3,2", help="shape functions per link: v,w,theta")
    ap.add_argument("--no-steps", action="store_true", help="skip the integrator-step timing")
    ap.add_argument("--repeats", type=int, default=7, help="timing batches per measurement (best is kept)")
    args = ap.parse_args(argv)
    links = [int(x) for x in args.links.split(",")]
    shapes = tuple(int(x) for x in args.shapes.split(","))
    rng = np.random.default_rng(0)
    print(f"OPENBLAS_NUM_THREADS = {os.environ.get('OPENBLAS_NUM_THREADS', 'unset (all cores)')}, "
          f"{os.cpu_count()} cores")
    rows = []
    for nl in links:
        robot = example_robots.elastic_chain(nl, shapes=shapes)
        model = direct.build_model(robot)
        D = model.data
        q, dq, tau = state(model, rng)
        a_dir = direct.accelerations(q, dq, tau, D)
        a_rec = sd.accelerations(q, dq, tau, D)
        agree = float(np.abs(a_dir - a_rec).max() / np.abs(a_dir).max())
        M, _ = direct.mass_and_rhs(q, dq, tau, D)
        sc = 1.0 / np.sqrt(np.diag(M))
        bound = float(np.finfo(float).eps * np.linalg.cond(M * sc[:, None] * sc[None, :]))
        W = sd.recursion_workspace(D)
        t_dir = best_time(_loop, (q, dq, tau, D, False, W), repeats=args.repeats)
        t_rec = best_time(_loop, (q, dq, tau, D, True, W), repeats=args.repeats)
        if args.no_steps:
            s_dir = s_rec = math.nan
        else:
            s_dir = step_time(robot, integrate.genalpha_run)
            s_rec = step_time(robot, sd.genalpha_run)
        rows.append((nl, D.n, t_dir, t_rec, agree, s_dir, s_rec, bound))
        print(f"  measured {nl} links", flush=True)
    n = [r[0] for r in rows]
    td = [r[2] for r in rows]
    tr = [r[3] for r in rows]
    print(f"\nForward dynamics ddq(q, dq, tau), shapes (v, w, theta) = {shapes} per link, best of {args.repeats}:")
    print(" links    n   direct [us]  recursive [us]  direct/rec  rec/link [us]  slope dir  slope rec"
          "  |ddq diff|/|ddq|  eps*kappa(M)")
    for i, (nl, nq, t_d, t_r, agree, _, _, bound) in enumerate(rows):
        print(f"{nl:6d} {nq:4d} {t_d * 1e6:13.1f} {t_r * 1e6:15.1f} {t_d / t_r:11.2f} {t_r / nl * 1e6:14.2f}"
              f" {slope(td, n, i):>10} {slope(tr, n, i):>10} {agree:17.1e} {bound:13.1e}")
    print("(eps*kappa(M): round-off bound of any backward-stable solve, kappa of the diagonally scaled M)")
    if not args.no_steps:
        print("\nIntegrator step (generalized-alpha, Newton to newton_tol, load case from rest):")
        print(" links    n   direct [us]  recursive [us]  direct/rec")
        for nl, nq, _, _, _, s_d, s_r, _ in rows:
            print(f"{nl:6d} {nq:4d} {s_d * 1e6:13.1f} {s_r * 1e6:15.1f} {s_d / s_r:11.2f}")

    def crossover(pairs, margin=1.1):
        """Smallest size from which the recursion is faster by more than `margin` at every larger
        measured size (ratios within +-10 % are a tie on a shared machine)."""
        best = None
        for nl, t_direct, t_rec in sorted(pairs, reverse=True):
            if t_direct / t_rec <= margin:
                break
            best = nl
        return best

    c_eval = crossover([(r[0], r[2], r[3]) for r in rows])
    print("\ncrossover (recursion faster by > 10 % from here on, ties below):")
    print(f"  forward dynamics: {c_eval} links" if c_eval else "  forward dynamics: none in the measured range")
    if not args.no_steps:
        c_step = crossover([(r[0], r[5], r[6]) for r in rows])
        print(f"  integrator step:  {c_step} links" if c_step else "  integrator step:  none in the measured range")
    print(f"select_forward_dynamics('auto') uses the recursion from CROSSOVER_LINKS = {sd.CROSSOVER_LINKS} links on")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
