"""Ahead-of-time warm-up of every numba kernel path (issue 17): `python -m flexrobot_sim.kernels`.

`make setup` runs this once, so the first command afterwards loads the kernels from numba's cache
(`cache=True`: `__pycache__` next to each source, or NUMBA_CACHE_DIR) instead of compiling them by
surprise.  It runs the real code paths on tiny robots rather than compiling by hand-written
signatures, so every argument type is exactly what a simulation passes:

  the rigid robot's walk (gravity compensation, rigid end-effector pose), direct and recursive
  dynamics (integrator, static start, feed-forward, end effector, root loads), prescribed joints,
  the model's other entry points (energy, accelerations, gravity torques), the damage
  accumulator's feed and result, and the other fatigue kernels (the periodic steady state's
  counting, batch rainflow, Haigh, Woehler).

The kernels take no layout-dependent types (ModelData holds the robot as arrays of fixed rank,
so one compiled signature serves 1..N links, any shape-function count and any joint kinds:
test/test_kernels_compile.py checks the dispatchers' signature lists).  `cold_notice` tells a CLI
whether a cold compile is about to happen (an edited kernel source), so it can say so first.
"""

from __future__ import annotations

import gc
import sys
import time
from collections.abc import Callable

import numpy as np

# Cold compile seconds per group, only to announce "about N s" before a cold compile: one process
# on this 2-core machine with little else running, garbage collector on (2026-12-18, every group in
# turn: rigid robot 3.8 s, direct 27.3 s, recursive 23.3 s, accumulator 3.3 s, fatigue 2.2 s; a cold
# `flexrobot simulate` of the default robot took 61.5 s), rounded up.
_COLD_S = {"rigid robot": 4.0, "direct dynamics": 30.0, "recursive dynamics": 25.0, "prescribed joints": 1.0,
           "model functions": 1.0, "damage accumulator": 4.0, "fatigue kernels": 3.0}


def _tiny_move(spec: dict, *, dynamics: str, prescribed: tuple[int, ...] = ()) -> dict:
    """spec with a 0.6 mrad move and no dwell (a few samples), the given dynamics and prescribed joints."""
    spec = dict(spec)
    nj = len(spec["joints"])
    start = spec["trajectory"]["waypoints"][0]
    spec["trajectory"] = dict(spec["trajectory"], waypoints=[start, [s + 6e-4 for s in start]], dwell=0.0,
                              v_max=[1.0] * nj, a_max=[4.0] * nj, j_max=[40.0] * nj)
    spec["simulation"] = dict(spec.get("simulation") or {}, dynamics=dynamics)
    spec["joints"] = [dict(j, prescribed=i in prescribed) for i, j in enumerate(spec["joints"])]
    return spec


def _chain(n_links: int, *, dynamics: str, prescribed: tuple[int, ...] = (), static_start: bool = True):
    from .example_robots import elastic_chain_spec
    from .robot import parse_robot

    spec = elastic_chain_spec(n_links, rigid_base=True, static_start=static_start)
    return parse_robot(_tiny_move(spec, dynamics=dynamics, prescribed=prescribed))


def _simulate(robot) -> None:
    from .simulate import simulate

    simulate(robot, cycles=1, rate_hz=200.0)


def _rigid() -> None:
    """The undeformed robot's one walk (rigid_robot._rigid_series: the gravity compensation of
    every simulation and the rigid end-effector pose)."""
    from .dynamics.model import build_model
    from .dynamics.rigid_robot import rigid_end_effector_pose_series

    m = build_model(_chain(1, dynamics="direct"))
    rigid_end_effector_pose_series(np.full((1, m.nj), 1e-3), m.data)


def _direct() -> None:
    """The chain walk (through chain()), a simulation, then the end-effector poses: Python over
    its series kernels (the root loads' walk), here so that no other group waits for them."""
    from .dynamics.end_effector import end_effector_pose_series
    from .dynamics.kinematics import chain
    from .dynamics.model import build_model

    robot = _chain(1, dynamics="direct")
    m = build_model(robot)
    q = np.full(m.n, 1e-3)
    chain(q, q, m.data)
    _simulate(robot)
    m.end_effector(q)
    end_effector_pose_series(q[None, :], m.data)


def _recursive() -> None:
    """The recursion's single-state accelerations (generalized_forces + subsystem_solve_into, the
    recursion itself, compiled on its own), then the recursive stepper alone, on the Simulator's
    own arrays (two steps from rest): the rest of a simulation's path is the direct group's, which
    may be compiling in parallel."""
    from .dynamics import subsystem_dynamics
    from .dynamics.solver_interface import Reference, StepState
    from .simulate import Simulator

    sim = Simulator(_chain(2, dynamics="recursive"), rate_hz=200.0, cycles=1)
    D = sim.model.data
    subsystem_dynamics.accelerations(np.full(D.n, 1e-3), np.full(D.n, 1e-2), np.zeros(D.nj), D)
    z = np.zeros(D.n)
    des = np.zeros((2, D.nj))
    ref = Reference(q_d=des, dq_d=des, ddq_d=des, tau_ff=des, prescribed=sim.presc)
    sim._stepper()(D, StepState(q=z, v=z, a=z, acc=z), ref, sim.gains.controller(), sim.tangent, sim.settings)


def _prescribed() -> None:
    for dynamics in ("direct", "recursive"):
        _simulate(_chain(1, dynamics=dynamics, prescribed=(0,), static_start=False))


def _model_functions() -> None:
    from .dynamics import stress
    from .dynamics.model import build_model, energy
    from .dynamics.rigid_robot import gravity_torques

    m = build_model(_chain(2, dynamics="auto"))
    D = m.data
    q = np.full(D.n, 1e-3)
    dq = np.full(D.n, 1e-2)
    tau = np.zeros(D.nj)
    energy(q, dq, D)
    m.accelerations(q, dq, tau)
    gravity_torques(q[:D.nj].copy(), D)
    stress.axial_extension(m, q, dq, dq, 0)


def _material():
    from flexrobot_fatigue.material import load_materials

    return next(iter(load_materials().values()))


def _accumulator() -> None:
    from flexrobot_fatigue import accumulator

    accumulator.load_kernels(_material())   # feed() (one kernel, in this thread or in threads) and result()


def _fatigue() -> None:
    """The periodic steady state's counting, the batch rainflow, Haigh and Woehler."""
    from flexrobot_fatigue import haigh, periodic, rainflow, woehler

    mat = _material()
    x = 1e8 * np.sin(np.arange(20.0))
    periodic.analyse_period(x, 0.5 * x, mat, t_cycle_s=1.0)
    rainflow.extract_cycles(x)
    haigh.endurance_amplitude(x, mat, haigh.HAIGH_METHODS[0])
    woehler.cycles_to_failure(np.abs(x), 1e8, 5.0, 1e6)


# (label, run): in the order `make setup` reports them
GROUPS: list[tuple[str, Callable[[], None]]] = [
    ("rigid robot", _rigid),
    ("direct dynamics", _direct),
    ("recursive dynamics", _recursive),
    ("prescribed joints", _prescribed),
    ("model functions", _model_functions),
    ("damage accumulator", _accumulator),
    ("fatigue kernels", _fatigue),
]


def dispatchers() -> dict[str, object]:
    """Every numba dispatcher of the simulator and fatigue packages, by qualified name."""
    import importlib
    import pkgutil

    from numba.core.registry import CPUDispatcher

    import flexrobot_fatigue
    import flexrobot_sim

    found = {}
    for pkg in (flexrobot_sim, flexrobot_fatigue):
        for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".", onerror=lambda _name: None):
            if info.ispkg:
                continue
            try:
                mod = importlib.import_module(info.name)
            except Exception:  # noqa: BLE001 - optional modules (rclpy nodes, review) may not import
                continue
            for name, obj in vars(mod).items():
                if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == mod.__name__:
                    found[f"{mod.__name__}.{name}"] = obj
    return found


def _entry_points():
    """(group, dispatcher) of the kernels a simulation calls from Python."""
    from .dynamics import integrate, model, rigid_robot, stress, subsystem_dynamics

    return [("direct dynamics", integrate.genalpha_run), ("direct dynamics", model.mass_and_rhs),
            ("rigid robot", rigid_robot._rigid_series), ("direct dynamics", stress.root_loads_series),
            ("recursive dynamics", subsystem_dynamics.genalpha_run)]


def cold_groups() -> list[str]:
    """The groups whose entry kernels have no fresh entry in numba's cache index (never compiled
    here, or their source edited since): reading one small index file per kernel, no compilation."""
    cold = []
    for group, d in _entry_points():
        cache = getattr(d, "_cache", None)
        index = getattr(cache, "_cache_file", None)
        if index is None or d.signatures:         # no cache at all, or already compiled in this process
            continue
        try:
            fresh = bool(index._load_index())
        except Exception:  # noqa: BLE001 - an unreadable index is a cold one
            fresh = False
        if not fresh and group not in cold:
            cold.append(group)
    return cold


_announced = False


def cold_notice(stream=None, *, dynamics: str | None = None) -> None:
    """Print once "compiling simulation kernels (once, about N s)" when a simulation is about to
    compile its kernels (cold cache), so that the wait is explained before it starts. dynamics
    ("direct" or "recursive", the simulation's forward dynamics): N counts only the groups it
    compiles (every simulation the direct group's walks; the recursive stepper only for the
    recursion); None: every cold group."""
    global _announced
    if _announced:
        return
    cold = cold_groups()
    if dynamics == "direct":
        cold = [g for g in cold if g != "recursive dynamics"]
    if cold:
        _announced = True
        eta = sum(_COLD_S[g] for g in cold)
        print(f"compiling simulation kernels (once, about {eta:.0f} s)", file=stream or sys.stderr, flush=True)


def _option_values(self) -> dict:
    """numba's TargetConfig.values() (every option of a flag set, defaults filled in, in the
    options' order) as one merge of the class's defaults with the set values: the same dict."""
    cls = type(self)
    defaults = cls.__dict__.get("_flexrobot_defaults")
    if defaults is None:
        defaults = {name: option.default for name, option in cls.options.items()}
        cls._flexrobot_defaults = defaults
    return {**defaults, **self._values}


def quick_flag_comparison() -> None:
    """Let numba compare and hash compile-flag sets by a dict merge (_option_values) instead of
    one property read per option. Its overload resolution compares flag sets at every typed call:
    7.7 M property reads in one half of the warm-up, 8.5 s of a profiled 68 s; and their cost
    varies with the process's memory layout (CPython 3.11's type attribute cache is indexed by
    the names' addresses): 21.6 of 81 s when `python -m` ran the same half. The compiled code is
    the same (test_kernels_compile checks the dicts against numba's own values())."""
    from numba.core import targetconfig  # (here: the parent of the workers spawns them first)

    targetconfig.TargetConfig.values = _option_values


def _run_groups(numbers: list[int], out) -> None:
    global _announced
    _announced = True               # these progress lines say it already: no cold_notice
    quick_flag_comparison()
    # numba's compiler makes millions of short-lived objects; the cyclic garbage collector's passes
    # over them cost 10-20 % of a group's compile (direct group 46.5 -> 36.8 s, peak RSS 378 ->
    # 582 MB): off in this short-lived warm-up process, the garbage is freed when it exits
    gc.disable()
    for i in numbers:
        label, run = GROUPS[i - 1]
        print(f"compiling simulation kernels: {i}/{len(GROUPS)} {label} ...", file=out, flush=True)
        t = time.perf_counter()
        run()
        print(f"compiling simulation kernels: {i}/{len(GROUPS)} {label} done in {time.perf_counter() - t:.1f} s",
              file=out, flush=True)


# The two halves of a parallel warm-up (group numbers), each about 26-27 s of compiling: the direct
# group (the chain walk, then a simulation), the model's other entry points (Python over kernels
# compiled by then) and the fatigue kernels, against the rigid walk, the accumulator and the
# recursion (2026-12-18, python -m flexrobot_sim.kernels, fresh cache, three runs: 24.5-25.8 + 0.0
# + 1.9-2.1 s against 3.2-3.4 + 2.4-2.5 + 21.0-21.5 s).  The rigid walk and the accumulator come first
# in theirs: the other half's simulation and periodic counting find them cached.  The direct group
# compiles the chain walk on its own, through chain(), before the simulation: compiled inside the
# stepper's compile (genalpha_run -> mass_and_rhs -> chain -> _chain_walk) the same walk took
# 16.9 s instead of 8.2-8.7 s (numba's compile events, one signature either way; measured before
# quick_flag_comparison, whose memory-layout-dependent cost is the likely cause).
_HALVES = ([2, 5, 7], [1, 6, 3])


def _check(numbers, checked: set) -> float:
    """Run the groups numbered `numbers` not in `checked` (from the cache, after a warm-up
    process compiled them), add them to it; returns seconds."""
    t = time.perf_counter()
    for i in numbers:
        if i not in checked:
            GROUPS[i - 1][1]()
            checked.add(i)
    return time.perf_counter() - t


def warm_up(stream=None, *, jobs: int | None = None) -> float:
    """Compile (or load from cache) every kernel path, one progress line per group; returns seconds.
    jobs > 1: the halves in two processes (numba's cache files are written atomically), then
    every group once more here, from the cache, to check that nothing is left to compile."""
    import os
    import subprocess

    out = stream or sys.stdout
    jobs = min(2, os.cpu_count() or 1) if jobs is None else jobs
    t0 = time.perf_counter()
    global _announced
    _announced = True
    if jobs > 1:
        procs = {i: subprocess.Popen([sys.executable, "-m", "flexrobot_sim.kernels", "--groups",
                                      ",".join(map(str, half))]) for i, half in enumerate(_HALVES)}
        # the modules the check runs, imported while the workers compile (~0.7 s, else after them)
        import flexrobot_fatigue.periodic  # noqa: F401

        from . import simulate  # noqa: F401
        codes, checked, check_s = {}, set(), 0.0
        # a half's groups are checked from the cache as soon as its process is done (its core is
        # free while the other half may still compile); the groups of no half (prescribed joints) last
        while len(codes) < len(procs):
            for i, p in procs.items():
                if i in codes or p.poll() is None:
                    continue
                codes[i] = p.returncode
                if p.returncode == 0:
                    check_s += _check(_HALVES[i], checked)
            if len(codes) < len(procs):
                time.sleep(0.02)
        if any(codes.values()):
            raise RuntimeError(f"kernel warm-up failed (exit codes {[codes[i] for i in sorted(codes)]})")
        check_s += _check(range(1, len(GROUPS) + 1), checked)
        print(f"compiling simulation kernels: checked, all loaded from the cache in {check_s:.1f} s",
              file=out, flush=True)
    else:
        _run_groups(list(range(1, len(GROUPS) + 1)), out)
    total = time.perf_counter() - t0
    print(f"compiling simulation kernels: all {len(GROUPS)} groups in {total:.1f} s", file=out, flush=True)
    return total


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m flexrobot_sim.kernels", description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=None, help="processes (default: up to 2, the cores)")
    ap.add_argument("--groups", default=None, help=argparse.SUPPRESS)     # a worker of warm_up
    args = ap.parse_args(argv)
    if args.groups:
        import os

        _run_groups([int(x) for x in args.groups.split(",")], sys.stdout)
        # a warm-up worker: its cache files are written; skip the interpreter's teardown of numba's
        # heap (~0.9 s at the end of the direct group's process, on the warm-up's critical path)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    else:
        warm_up(jobs=args.jobs)
    return 0


if __name__ == "__main__":
    # run in the imported module, not this __main__ copy: simulate.py's cold_notice reads its state
    from flexrobot_sim.kernels import main as _main

    sys.exit(_main())
