"""Issue 17: compile once at set-up, never by surprise.

After flexrobot_sim.kernels' warm-up, robots of any layout (1..3 elastic links, other shape-function
counts and kinds, prescribed joints, direct or recursive dynamics, other fatigue variants) run on
the kernels already compiled: no numba dispatcher gains a signature.  A kernel argument whose numba
type depended on the layout (an array rank, a dtype, a non-contiguous view, a tuple length) would
add one here.  The cold-cache notice is checked on an empty NUMBA_CACHE_DIR without compiling."""

import os
import re
import subprocess
import sys

import numpy as np
import pytest

from flexrobot_sim import kernels
from flexrobot_sim.example_robots import elastic_chain_spec
from flexrobot_sim.robot import load_robot, parse_robot
from flexrobot_sim.simulate import simulate

_TINY = {"trajectory.waypoints": [[0.0, 0.3, -0.6], [0.0006, 0.3006, -0.6006]], "trajectory.dwell": 0.0}


@pytest.fixture(scope="module")
def warm():
    for _, run in kernels.GROUPS:
        run()
    return {name: list(d.signatures) for name, d in kernels.dispatchers().items()}


def _chain(n_links, *, shapes=(3, 3, 2), kind="poly", prescribed=(), dynamics="auto", rigid_base=False):
    spec = elastic_chain_spec(n_links, shapes=shapes, kind=kind, rigid_base=rigid_base)
    return parse_robot(kernels._tiny_move(spec, dynamics=dynamics, prescribed=prescribed))


def _layouts():
    yield "default robot, auto (recursive)", load_robot(None, dict(_TINY))
    yield "default robot, direct, v=4 w=2 theta=1", load_robot(None, {
        **_TINY, "simulation.dynamics": "direct", "simulation.shape_functions.v": 4,
        "simulation.shape_functions.w": 2, "simulation.shape_functions.theta": 1})
    yield "default robot, recursive, prescribed base, eigen shapes", load_robot(None, {
        **_TINY, "simulation.dynamics": "recursive", "joints.1.prescribed": True,
        "simulation.shape_functions.kind": "eigen", "simulation.static_start": False})
    yield "1 link, auto (direct)", _chain(1)
    yield "1 link, prescribed, S235-like shapes (1, 1, 1)", _chain(1, shapes=(1, 1, 1), prescribed=(0,))
    yield "1 link, recursive, 5 shape functions each", _chain(1, shapes=(5, 5, 5), dynamics="recursive")
    yield "3 links, recursive, rigid base", _chain(3, shapes=(2, 3, 1), rigid_base=True)
    yield "3 links, direct, two prescribed joints", _chain(3, prescribed=(0, 2), dynamics="direct")


def _new_signatures(before):
    grown = {}
    for name, d in kernels.dispatchers().items():
        new = [s for s in d.signatures if s not in before.get(name, [])]
        if new:
            grown[name] = new
    return grown


def test_warm_up_compiles_the_entry_kernels(warm):
    for group, d in kernels._entry_points():
        assert d.signatures, f"{group}: {d.py_func.__qualname__} was not compiled by the warm-up"


@pytest.mark.parametrize("label, robot", list(_layouts()), ids=lambda x: x if isinstance(x, str) else "")
def test_no_kernel_specialises_on_the_robot_layout(warm, label, robot):
    r = simulate(robot, cycles=1, rate_hz=200.0)
    assert np.all(np.isfinite(r.sigma_pa)) and r.t_s.size >= 2
    grown = _new_signatures(warm)
    assert not grown, f"{label}: new numba signatures (a layout-dependent kernel type): {grown}"


def test_model_entry_points_of_other_layouts_reuse_the_kernels(warm):
    from flexrobot_sim.dynamics import subsystem_dynamics
    from flexrobot_sim.dynamics.model import build_model

    for robot in (_chain(1, shapes=(2, 1, 1)), _chain(3)):
        m = build_model(robot)
        D = m.data
        q = np.zeros(D.n)
        m.energy(q, q)
        m.accelerations(q, q, np.zeros(D.nj))
        subsystem_dynamics.accelerations(q, q, np.zeros(D.nj), D)
    assert not _new_signatures(warm)


def test_fatigue_variants_reuse_the_kernels(warm):
    """The accumulator of a history and the periodic steady state of one period (the study's and
    `flexrobot fatigue --periodic`'s counting), every Haigh and Miner variant."""
    from flexrobot_fatigue.accumulator import DamageAccumulator
    from flexrobot_fatigue.haigh import HAIGH_METHODS
    from flexrobot_fatigue.material import get_material
    from flexrobot_fatigue.periodic import analyse_period
    from flexrobot_fatigue.woehler import MINER_VARIANTS

    t = np.arange(50.0) * 1e-3
    sigma, tau = 3e8 * np.sin(40 * t), 1e8 * np.cos(40 * t)
    mat = get_material("S355")
    for haigh in HAIGH_METHODS:
        for miner in MINER_VARIANTS:
            acc = DamageAccumulator(mat, angles_deg=[0.0, 30.0, 60.0], haigh=haigh, miner=miner)
            acc.feed(t, sigma, tau)
            acc.result()
            analyse_period(sigma, tau, mat, t_cycle_s=0.05, angles_deg=[0.0, 45.0], haigh=haigh, miner=miner)
    assert not _new_signatures(warm)


def _python(code: str, cache_dir: str | None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if cache_dir is None:
        env.pop("NUMBA_CACHE_DIR", None)
    else:
        env["NUMBA_CACHE_DIR"] = cache_dir
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)


def test_cold_cache_is_announced_once_before_compiling(tmp_path):
    code = ("from flexrobot_sim import kernels; print(kernels.cold_groups()); "
            "kernels.cold_notice(); kernels.cold_notice()")
    p = _python(code, str(tmp_path))
    assert p.returncode == 0, p.stderr
    assert "direct dynamics" in p.stdout and "recursive dynamics" in p.stdout
    lines = [s for s in p.stderr.splitlines() if s.startswith("compiling simulation kernels")]
    assert len(lines) == 1 and "(once, about" in lines[0], p.stderr
    assert not list(tmp_path.rglob("*.nbc"))          # the check compiled nothing


def test_cold_notice_counts_only_what_the_simulation_compiles(tmp_path):
    """A direct-dynamics simulation never compiles the recursive stepper: its estimate leaves it out."""
    code = ("import sys; from flexrobot_sim import kernels; "
            "kernels.cold_notice(sys.stdout, dynamics='direct'); kernels._announced = False; "
            "kernels.cold_notice(sys.stdout, dynamics='recursive')")
    p = _python(code, str(tmp_path))
    assert p.returncode == 0, p.stderr
    direct, recursive = (float(m) for m in re.findall(r"about (\d+) s", p.stdout))
    assert direct == kernels._COLD_S["rigid robot"] + kernels._COLD_S["direct dynamics"]
    assert recursive == direct + kernels._COLD_S["recursive dynamics"]


def test_quick_flag_comparison_gives_numbas_own_values(monkeypatch):
    """The warm-up's flag comparison (kernels.quick_flag_comparison) must be numba's: the same
    dict, order included, so equal flag sets stay equal and hash alike, and different ones differ."""
    from numba.core import targetconfig
    from numba.core.compiler import Flags

    def numbas(flags):                         # TargetConfig.values as numba writes it
        return {k: getattr(flags, k) for k in flags.options}

    monkeypatch.setattr(targetconfig.TargetConfig, "values", targetconfig.TargetConfig.values)
    plain, tuned = Flags(), Flags()
    tuned.nrt = True
    tuned.no_cpython_wrapper = True
    tuned.fastmath = {"nnan"}
    before = [numbas(plain), numbas(tuned)]
    hashes = [hash(plain), hash(tuned)]
    kernels.quick_flag_comparison()
    assert targetconfig.TargetConfig.values is kernels._option_values
    for flags, expected, h in zip((plain, tuned), before, hashes, strict=True):
        assert list(flags.values().items()) == list(expected.items())
        assert hash(flags) == h
    same = Flags()
    same.nrt, same.no_cpython_wrapper, same.fastmath = True, True, {"nnan"}
    assert same == tuned and plain != tuned and hash(same) == hash(tuned)


def test_warm_cache_is_not_announced(warm):
    code = "from flexrobot_sim import kernels; print(kernels.cold_groups()); kernels.cold_notice()"
    p = _python(code, os.environ.get("NUMBA_CACHE_DIR"))
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]" and "compiling" not in p.stderr


def test_study_progress_shows_at_once_and_its_eta_leaves_out_the_first_result(monkeypatch):
    """A cold first configuration (100 s of compiling) must not inflate the ETA of the others (1 s each)."""
    import io
    from types import SimpleNamespace

    from flexrobot_sim.study import runner

    clock = iter([0.0, 100.0, 101.0, 102.0])
    monkeypatch.setattr(runner, "time", SimpleNamespace(perf_counter=lambda: next(clock)))
    out = io.StringIO()
    p = runner.Progress(stream=out, enabled=False).stage("simulate", 10)
    assert out.getvalue().splitlines() == ["simulate: [0/10] started"]     # before any result
    for c in range(3):
        p.advance(f"c={c}")
    lines = out.getvalue().splitlines()
    assert "ETA after the next result" in lines[1]
    assert lines[2].endswith("(elapsed 101.0 s, ETA 8 s)")      # 1 s per result x 8 left
    assert lines[3].endswith("(elapsed 102.0 s, ETA 7 s)")      # not 102 / 3 x 7 = 238 s


def test_initial_accelerations_equal_the_first_order_rhs():
    """The simulate path's initial ddq (Simulator._accelerations, from mass_and_rhs and pd_torque, so
    that a simulation does not compile integrate.first_order_rhs: issue 17) equals the Radau right-hand
    side's ddq to rounding, free and with a prescribed joint (whose entries are ddq_d exactly).
    Last in this file: first_order_rhs's new signature must not count against the layout tests."""
    from flexrobot_sim.dynamics.integrate import first_order_rhs
    from flexrobot_sim.simulate import Simulator

    rng = np.random.default_rng(7)
    for robot in (_chain(1, dynamics="direct"), _chain(2, prescribed=(1,), dynamics="direct")):
        sim = Simulator(robot, rate_hz=200.0)
        D, g = sim.model.data, sim.gains
        q, v = rng.normal(0.0, 1e-2, D.n), rng.normal(0.0, 0.1, D.n)
        qd, dqd, ddqd, ff = (rng.normal(0.0, 0.1, D.nj) for _ in range(4))
        acc = sim._accelerations(q, v, qd, dqd, ddqd, ff)
        ref = first_order_rhs(np.concatenate([q, v]), qd, dqd, ddqd, ff, g.kp, g.kd, g.tau_max, sim.presc, D)[D.n:]
        np.testing.assert_allclose(acc, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
        for j in np.flatnonzero(sim.presc):
            assert acc[j] == acc[D.nj + j] == ddqd[j]


def test_kernels_without_an_entry_wrapper_are_private():
    # dynamics/jit.internal kernels crash the process when called from Python: none may look public
    internal = [name for name, d in kernels.dispatchers().items() if d.targetoptions.get("no_cpython_wrapper")]
    assert len(internal) >= 15             # the discovery finds them (19 on 2026-12-18)
    assert [n for n in internal if not n.rpartition(".")[2].startswith("_")] == []
