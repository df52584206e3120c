"""The search loop: optuna's multi-objective TPE (the default) or NSGA-II, ask/tell, over the
study's evaluation, durable and parallel.

Each batch asks as many points as there are workers, prunes those the study's constraints
exclude (status ``skipped``, never simulated, not counted as trials of the budget), simulates
the rest on the study's executor (local process pool or Dask), estimates the fatigue lifetime
of every one of them (Algorithm 2, the study's fatigue stage) and tells the results in the
order of the trial numbers. The lifetime enters the sampler as the constraint
(required_life_h - L) / required_life_h <= 0 (constraints_func: TPE's constrained density
estimate, NSGA-II's constrained domination of Deb et al. 2002), or, with
``objectives: [J_m, J_osc, lifetime]``, also as a third objective.

Durability: every trial's result is committed to DIR/study.sqlite (the study's store) as it
arrives, the optimiser's state to DIR/optuna.sqlite (optuna's RDB storage). A kill at any moment
leaves at most the asked, untold trials; --resume tells those from the store, or evaluates
them again, and goes on. The sampler of trial n is seeded with (seed, n), so the sequence of
points depends only on the seed and the results told before (on one worker: the same trials as
an uninterrupted run).
"""

import hashlib
import itertools
import json
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexrobot_common.errors import UserError
from flexrobot_sim.optimize import hypervolume as hv
from flexrobot_sim.optimize.report import write_report
from flexrobot_sim.optimize.results import OptimizeResult, assemble, objective_matrix, write_csv
from flexrobot_sim.optimize.space import OBJECTIVE_COLUMNS, OptimizeSpec
from flexrobot_sim.robot import load_robot
from flexrobot_sim.study import evaluate as _evaluate
from flexrobot_sim.study import fatigue_stage as _fatigue
from flexrobot_sim.study.evaluate import error_status
from flexrobot_sim.study.reference_trajectory import reference_trajectory
from flexrobot_sim.study.results import read_csv
from flexrobot_sim.study.runner import Progress, make_executor
from flexrobot_sim.study.store import StudyStore, check_writable
from flexrobot_sim.study.validate import validate_spec

OPTUNA_DB = "optuna.sqlite"
OPTUNA_STUDY = "flexrobot-optimize"
# stop when the constraints prune this many asked points in a row (the feasible region is tiny)
MAX_PRUNED_IN_A_ROW = 1000


def run_name(n: int) -> str:
    return f"t{n:04d}.mcap"


def trial_task(task: dict) -> dict:
    """In a worker: simulate one trial (the study's evaluate) and, when it ran, estimate its
    lifetime from the saved run (the study's fatigue stage)."""
    sim = task["evaluate_fn"](task)
    fat = None
    if sim["status"] == "ok":
        fat = task["fatigue_fn"](dict(c=task["c"], params=task["params"], out_dir=task["out_dir"], mcap=sim["mcap"],
                                      point_materials=sim.get("point_materials") or {},
                                      angles_deg=task["angles_deg"], haigh=task["haigh"], miner=task["miner"]))
    return dict(c=task["c"], sim=sim, fatigue=fat)


def life_constraint(lifetime_h: float | None, required_life_h: float) -> float:
    """(required - L) / required, clipped to [-1e6, 1] (finite for an infinite life); 1 when no
    lifetime could be estimated; 0 (met) for every estimated lifetime when required_life_h is 0
    (no requirement)."""
    if lifetime_h is None:
        return 1.0
    if required_life_h <= 0:
        return 0.0
    return float(min(1.0, max(-1e6, (required_life_h - lifetime_h) / required_life_h)))


class OptimizeProgress(Progress):
    """The study's progress (rich bar with ETA on a terminal, log lines otherwise), its
    description carrying the current hypervolume."""

    def advance(self, message: str, hypervolume: float | None = None) -> None:
        bar = getattr(self, "_bar", None)
        if bar is not None and hypervolume is not None:
            bar.update(self._task, description=f"{self.title} (hypervolume {hypervolume:.4f})")
        super().advance(message if hypervolume is None else f"{message}; hypervolume {hypervolume:.4f}")


@dataclass
class OptimizeRun:
    result: OptimizeResult
    out_dir: Path
    csv_path: Path
    report_path: Path
    figures: dict[str, Path]
    evaluated_now: int
    wall_s: float


def validate_space(spec: OptimizeSpec) -> None:
    """Every parameter's range ends and every choice (e.g. a material) load on the robot."""
    validate_spec(spec.study)
    robot = str(spec.study.robot_path) if spec.study.robot_path else None
    ref = spec.study.reference_overrides()
    for p in spec.parameters:
        for v in p.corners():
            try:
                load_robot(robot, {**ref, **spec.study.set, p.key: v})
            except UserError as exc:
                raise UserError(f"optimize parameter {p.key!r} = {v!r}: {exc}") from None


def _sampler(spec: OptimizeSpec, seed: int, n: int, constraint: dict[int, float]):
    """The sampler (TPE or NSGA-II) for asking trial n; constraints_func reads the life constraint
    told with a trial (the sampler stores it with the trial in optuna's storage, so it survives a
    resume)."""
    import optuna  # why: heavy optional dependency, imported when a search runs

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        # constraints_func is deprecated in optuna 5 for Trial.set_constraint, which needs the live
        # Trial object: a resumed run tells trials asked by the killed process by number
        warnings.simplefilter("ignore", FutureWarning)
        seed_n = (seed * 1_000_003 + n) % 2 ** 32
        constraints = lambda t: [constraint.get(t.number, 1.0)]  # noqa: E731
        if spec.sampler == "tpe":        # multi-objective TPE; its first `population` trials are random
            return optuna.samplers.TPESampler(n_startup_trials=spec.population, seed=seed_n, multivariate=True,
                                              constraints_func=constraints)
        return optuna.samplers.NSGAIISampler(population_size=spec.population, seed=seed_n,
                                             constraints_func=constraints)


def initial_corners(spec: OptimizeSpec) -> list[dict]:
    """The box corners that replace random points of the first `population` trials (TPE's random
    start-up trials, NSGA-II's first generation): every corner when they fit in one population,
    else the two ends of the diagonal (all low, all high).
    The ends of a mass-stiffness front lie on the faces of the box (thinnest walls, widest tubes),
    which random points reach late (benchmarks/optimize_bench.py)."""
    sets = [p.corners() for p in spec.parameters]
    if math.prod(len(c) for c in sets) <= spec.population:
        points = itertools.product(*sets)
    else:
        points = [tuple(c[0] for c in sets), tuple(c[-1] for c in sets)]
    return [{p.key: v for p, v in zip(spec.parameters, point, strict=True)} for point in points]


def _distributions(spec: OptimizeSpec) -> dict:
    from optuna.distributions import (  # why: optuna only for a search
        CategoricalDistribution,
        FloatDistribution,
    )

    return {p.key: CategoricalDistribution(list(p.choices)) if p.categorical else
            FloatDistribution(p.low, p.high, log=p.log, step=p.step) for p in spec.parameters}


def read_grid(grid_dir) -> np.ndarray:
    """(J_m, J_osc) of every simulated configuration of a study directory (--compare)."""
    path = Path(grid_dir) / "results.csv"
    if not path.is_file():
        raise UserError(f"--compare {str(grid_dir)!r}: not a study directory (no results.csv)")
    rows = [r for r in read_csv(path) if r.get("status") == "ok"]
    try:
        return np.array([[float(r["J_m_percent"]), float(r["J_osc_m"])] for r in rows]).reshape(-1, 2)
    except (KeyError, ValueError) as exc:
        raise UserError(f"--compare {str(path)!r}: not a study's results.csv ({exc})") from None


def current_hypervolume(spec: OptimizeSpec, result: OptimizeResult) -> float | None:
    feasible = [r for r in result.rows if r.feasible]
    if not feasible:
        return None
    F = objective_matrix(feasible, spec.objectives)
    # normalised by the range of every feasible trial so far (not only the front's): steadier
    lo, hi = F.min(axis=0), F.max(axis=0)
    return hv.normalised_hypervolume([F], lo, np.where(hi > lo, hi - lo, 1.0))[0]


def run_optimize(spec: OptimizeSpec, out_dir, *, trials: int | None = None, workers: int | None = None,
                 scheduler: str | None = None, resume: bool = False, seed: int | None = None,
                 compare=None, progress: Progress | None = None,
                 evaluate_fn: Callable = _evaluate.evaluate, fatigue_fn: Callable = _fatigue.fatigue_task,
                 mass_fn: Callable | None = None, validate: bool = True, figures: bool = True) -> OptimizeRun:
    """Run (or resume) the search into out_dir; write trials.csv, figures/ and report.md.

    evaluate_fn(task) -> row and fatigue_fn(task) -> row are the study's worker functions (or
    module-level stand-ins that pickle); mass_fn(robot_path, overrides) -> m_0 runs here.
    """
    t0 = time.perf_counter()
    trials = spec.trials if trials is None else trials
    seed = spec.seed if seed is None else seed
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise UserError(f"--trials must be at least 1, got {trials}")
    if seed < 0:
        raise UserError(f"--seed must be 0 or more, got {seed}")
    grid_F = read_grid(compare) if compare is not None else None
    if validate:
        validate_space(spec)
    spec.check_constraints()          # before DIR is touched: a space with nothing to simulate
    progress = progress or OptimizeProgress()
    out_dir = Path(out_dir)
    mass_fn = mass_fn or _evaluate.reference_mass
    executor = make_executor(workers, scheduler)
    check_writable(out_dir)
    canonical = {**spec.canonical, "seed": seed}
    spec_hash = hashlib.sha256(json.dumps(canonical, sort_keys=True).encode()).hexdigest()
    with executor:
        store = StudyStore.open(out_dir, spec_hash, canonical, resume=resume)
        try:
            for stale in (out_dir / "runs").glob(".*.part"):     # a run killed while writing its MCAP
                stale.unlink(missing_ok=True)
            m0 = store.get_meta("m0_kg")
            if m0 is None:
                robot = str(spec.study.robot_path) if spec.study.robot_path else None
                m0 = mass_fn(robot, spec.study.reference_overrides())
                store.set_meta("m0_kg", repr(float(m0)))
            m0 = float(m0)
            # the study's load case: a time-optimal one is planned once for the reference (DIR/trajectory.csv)
            load_case = reference_trajectory(spec.study, out_dir, resume=resume)
            evaluated = _search(spec, out_dir, store, executor, trials, seed, m0, progress, evaluate_fn, fatigue_fn,
                                load_case)
            result = assemble(spec, store.configs(), store.fatigue(), m0)
        finally:
            store.close()
    csv_path = write_csv(result, out_dir / "trials.csv")
    figs = {}
    if figures:
        from flexrobot_sim.optimize.figures import write_figures  # why: matplotlib, only with figures

        figs = write_figures(result, out_dir / "figures", grid_F)
    report_path = write_report(result, out_dir / "report.md", figs, out_dir, grid_F, seed)
    return OptimizeRun(result, out_dir, csv_path, report_path, figs, evaluated, time.perf_counter() - t0)


def _search(spec, out_dir, store, executor, trials, seed, m0, progress, evaluate_fn, fatigue_fn, load_case) -> int:
    import optuna  # why: heavy optional dependency, imported when a search runs
    import sqlalchemy  # why: optuna's storage engine, only with optuna
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    constraint: dict[int, float] = {}       # optuna trial number -> life constraint, for constraints_func
    storage = optuna.storages.RDBStorage(f"sqlite:///{(out_dir / OPTUNA_DB).resolve()}")
    # WAL + synchronous NORMAL as the study's store: a killed process loses no commit, and a
    # commit costs no fsync (optuna commits a few times per trial)
    sqlalchemy.event.listen(storage.engine, "connect", _sqlite_pragmas)
    storage.engine.dispose()
    study = optuna.create_study(storage=storage, study_name=OPTUNA_STUDY, load_if_exists=True,
                                directions=["minimize"] * len(spec.objectives),
                                sampler=_sampler(spec, seed, 0, constraint))
    dists = _distributions(spec)
    keys = spec.keys
    if not study.get_trials(deepcopy=False):         # a new search: its first generation starts at the corners
        for params in initial_corners(spec):
            study.enqueue_trial(params)

    def tell(number: int, n: int) -> None:
        """Tell the optimiser trial n's committed result (optuna trial `number`)."""
        row = store.configs()[n]
        if row["status"] == "skipped":
            study.tell(number, state=TrialState.PRUNED)
            return
        res = assemble(spec, {n: row}, {k: v for k, v in store.fatigue().items() if k == n}, m0).rows[0]
        known = all(getattr(res, OBJECTIVE_COLUMNS[o]) is not None for o in spec.objectives)
        if not res.ok or not known:
            study.tell(number, state=TrialState.FAIL)       # the samplers leave failed trials out
            return
        constraint[number] = life_constraint(res.lifetime_h, spec.required_life_h)
        study.tell(number, values=[float(v) for v in objective_matrix([res], spec.objectives)[0]])

    # recover: number the trials (a trial killed while being asked has incomplete params:
    # it is failed and skipped), tell what the store already holds, re-run what it does not
    committed = store.configs()
    n, pending = 0, []
    for t in sorted(study.get_trials(deepcopy=False), key=lambda t: t.number):
        if set(t.params) != set(keys):
            if t.state == TrialState.RUNNING:
                study.tell(t.number, state=TrialState.FAIL)
            continue
        n += 1
        if t.state == TrialState.RUNNING:
            params = {p.key: p.snap(t.params[p.key]) for p in spec.parameters}
            failed = spec.failed_constraint(params)
            if n not in committed and failed is not None:     # killed before its skip was committed
                store.put_config(dict(c=n, params=params, status="skipped", note=f"constraint {failed}"))
                committed = store.configs()
            if n in committed:
                tell(t.number, n)
            else:
                pending.append((n, t.number, params))
    done = sum(r["status"] != "skipped" for r in store.configs().values())
    workers = getattr(executor, "workers", None) or _dask_workers(executor)
    todo = max(0, trials - done)
    progress.log(f"optimize {spec.study.name!r}: {len(spec.parameters)} parameters, objectives "
                 f"{', '.join(spec.objectives)}, required life {spec.required_life_h:g} h; {done} trials done, "
                 f"{max(todo, len(pending))} to simulate" + (f", on {executor.description}" if todo else ""))
    progress.stage("optimize", max(todo, len(pending)))
    evaluated, pruned_in_a_row = 0, 0
    try:
        while True:
            batch, pending = pending, []
            need = min(workers, trials - done - len(batch))
            while len(batch) < need:
                n += 1
                study.sampler = _sampler(spec, seed, n, constraint)
                trial = study.ask(dists)
                params = {p.key: p.snap(trial.params[p.key]) for p in spec.parameters}
                failed = spec.failed_constraint(params)
                if failed is None:
                    pruned_in_a_row = 0
                    batch.append((n, trial.number, params))
                    continue
                store.put_config(dict(c=n, params=params, status="skipped", note=f"constraint {failed}"))
                study.tell(trial.number, state=TrialState.PRUNED)
                pruned_in_a_row += 1
                if pruned_in_a_row >= MAX_PRUNED_IN_A_ROW:
                    progress.log(f"optimize: the constraints pruned {pruned_in_a_row} points in a row; "
                                 f"stopping the search")
                    break
            if not batch:
                break
            tasks = [dict(c=k, params=params, overrides={**spec.study.overrides(params), **load_case},
                          robot_path=str(spec.study.robot_path) if spec.study.robot_path else None,
                          out_dir=str(out_dir), mcap=f"runs/{run_name(k)}", cycles=spec.study.cycles,
                          rate_hz=spec.study.rate_hz, warmup_cycles=spec.study.warmup_cycles,
                          settle_tol_m=spec.study.settle_tol_m,
                          angles_deg=list(spec.study.angles_deg), haigh=spec.study.haigh, miner=spec.study.miner,
                          evaluate_fn=evaluate_fn, fatigue_fn=fatigue_fn) for k, _, params in batch]
            for task, res, exc in executor.map_unordered(trial_task, tasks):
                if exc is not None:      # the worker failed outside the evaluation's own error handling
                    res = dict(c=task["c"], sim=dict(c=task["c"], params=task["params"], status=error_status(exc)),
                               fatigue=None)
                sim = {**res["sim"], "c": task["c"], "params": task["params"]}
                if res["fatigue"] is not None:
                    store.put_fatigue({**res["fatigue"], "c": task["c"]})
                store.put_config(sim)        # the trial's row last: its presence means "complete"
                evaluated += 1
                now = assemble(spec, store.configs(), store.fatigue(), m0)
                progress.advance(_describe(now.rows[[r.c for r in now.rows].index(task["c"])]),
                                 current_hypervolume(spec, now))
            for k, number, _ in sorted(batch):
                tell(number, k)
            done += len(batch)
            if pruned_in_a_row >= MAX_PRUNED_IN_A_ROW:
                break
    finally:
        progress.end()
    return evaluated


def _sqlite_pragmas(dbapi_connection, connection_record) -> None:
    cur = dbapi_connection.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.close()


def _dask_workers(executor) -> int:
    client = getattr(executor, "client", None)
    return max(1, len(client.scheduler_info().get("workers", {}))) if client is not None else 1


def _describe(r) -> str:
    if not r.ok:
        return f"trial {r.c} {r.status}"
    life = "not estimated" if r.lifetime_h is None else (
        "infinite" if math.isinf(r.lifetime_h) else f"{r.lifetime_h:.4g} h")
    return (f"trial {r.c}: mass {r.mass_kg:.4g} kg, J_osc {r.J_osc_m * 1e3:.4g} mm, lifetime {life}"
            f"{'' if r.feasible else ' (infeasible)'}")
