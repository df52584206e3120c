"""Algorithm 1 end to end, durable and parallel: grid -> simulations -> Pareto set -> fatigue of
the candidates -> final design -> results.csv, figures, report.md.

Work runs on a local process pool (default) or on a Dask distributed cluster (--scheduler);
every finished configuration is committed to SQLite at once, so --resume after a kill runs
only what is missing and ends with the same results as an uninterrupted run.
"""

import math
import multiprocessing
import os
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import forkserver
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.progress import Progress as RichProgress

from flexrobot_common.environ import environ_restored
from flexrobot_common.errors import UserError
from flexrobot_sim.review.live import LiveStudyLogger
from flexrobot_sim.study import evaluate as _evaluate
from flexrobot_sim.study import fatigue_stage as _fatigue
from flexrobot_sim.study.evaluate import error_status, run_name
from flexrobot_sim.study.reference_trajectory import reference_load_cases, reference_trajectory
from flexrobot_sim.study.report import write_report
from flexrobot_sim.study.results import StudyResult, assemble, write_csv
from flexrobot_sim.study.spec import StudySpec, grid
from flexrobot_sim.study.store import StudyStore, check_writable
from flexrobot_sim.study.validate import validate_spec

# Modules a forkserver imports once, so every pool worker starts warm.
_PRELOAD = ["numpy", "scipy", "flexrobot_sim.robot", "flexrobot_sim.simulate", "flexrobot_sim.bag",
            "flexrobot_fatigue.lifetime", "flexrobot_fatigue.replay", "flexrobot_sim.study.evaluate",
            "flexrobot_sim.study.fatigue_stage", "flexrobot_sim.study.warmup"]

Outcome = tuple[dict, object, BaseException | None]     # (task, result, exception)


# --- executors ---------------------------------------------------------------------------------
_ONE_THREAD = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def _start_forkserver_single_threaded() -> None:
    """Start the forkserver with one BLAS/OpenMP thread per worker (the pool is the parallelism;
    more threads per process would oversubscribe the cores). The caller's environment is restored."""
    with environ_restored(_ONE_THREAD):
        for k in _ONE_THREAD:
            os.environ.setdefault(k, "1")
        forkserver.ensure_running()


class LocalExecutor:
    """A ProcessPoolExecutor (forkserver workers); a worker that dies is retried once, alone."""

    def __init__(self, workers: int | None = None):
        self.workers = int(workers or os.cpu_count() or 1)
        self.pool = None
        self.description = f"local process pool, {self.workers} worker{'s' * (self.workers != 1)}"

    def _new_pool(self, workers: int) -> ProcessPoolExecutor:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(_PRELOAD)
        return ProcessPoolExecutor(max_workers=workers, mp_context=ctx)

    def __enter__(self):
        self.pool = self._new_pool(self.workers)
        return self

    def __exit__(self, exc_type, exc, tb):
        if self.pool is not None:
            if exc_type is not None:        # interrupted: drop queued work, stop running workers
                procs = list((getattr(self.pool, "_processes", None) or {}).values())
                self.pool.shutdown(wait=False, cancel_futures=True)
                for p in procs:
                    p.terminate()
            else:
                self.pool.shutdown(wait=True)
        return False

    def map_unordered(self, fn: Callable, tasks: list[dict]) -> Iterator[Outcome]:
        if not tasks:
            return
        _start_forkserver_single_threaded()     # lazily: a finished study starts no workers
        futures = {self.pool.submit(fn, t): t for t in tasks}
        broken = []
        for fut in as_completed(futures):
            try:
                yield futures[fut], fut.result(), None
            except BrokenProcessPool:
                broken.append(futures[fut])
            except Exception as exc:
                yield futures[fut], None, exc
        if broken:                          # whichever task killed its worker: rerun each alone
            self.pool.shutdown(wait=False, cancel_futures=True)
            for task in sorted(broken, key=lambda t: t["c"]):
                pool = self._new_pool(1)
                try:
                    yield task, pool.submit(fn, task).result(), None
                except BrokenProcessPool:
                    yield task, None, RuntimeError("the worker process died while running it")
                except Exception as exc:
                    yield task, None, exc
                finally:
                    pool.shutdown(wait=False, cancel_futures=True)
            self.pool = self._new_pool(self.workers)


class DaskExecutor:
    """Tasks on an existing Dask distributed cluster (the workers must see the study directory)."""

    def __init__(self, address: str, timeout_s: float = 4.0):
        self.address = address
        self.timeout_s = timeout_s
        self.client = None
        self.description = f"Dask scheduler {address}"

    def __enter__(self):
        if "://" not in self.address:
            raise UserError(f"--scheduler {self.address!r}: expected an address like tcp://HOST:PORT")
        from distributed import Client  # why: dask loads only for a distributed study

        try:
            self.client = Client(self.address, timeout=f"{self.timeout_s}s", set_as_default=False)
        except Exception as exc:   # OSError, TimeoutError, ValueError: all mean "cannot use it"
            msg = " ".join(str(exc).split()) or type(exc).__name__
            raise UserError(f"cannot reach the Dask scheduler {self.address!r}: {msg}") from None
        n = len(self.client.scheduler_info().get("workers", {}))
        self.description = f"Dask scheduler {self.address} ({n} worker{'s' * (n != 1)})"
        return self

    def __exit__(self, exc_type, exc, tb):
        if self.client is not None:
            self.client.close()
        return False

    def map_unordered(self, fn: Callable, tasks: list[dict]) -> Iterator[Outcome]:
        from distributed import as_completed as dask_completed  # why: dask loads only for a distributed study

        token = uuid.uuid4().hex[:8]
        futures = {self.client.submit(fn, t, pure=False, retries=1, key=f"flexrobot-{token}-c{t['c']}"): t
                   for t in tasks}
        for fut in dask_completed(list(futures), loop=self.client.loop):
            try:
                yield futures[fut], fut.result(), None
            except Exception as exc:
                yield futures[fut], None, exc


# --- progress ----------------------------------------------------------------------------------
class Progress:
    """A rich progress bar with ETA on a terminal, plain log lines otherwise."""

    def __init__(self, stream=None, enabled: bool | None = None):
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if enabled is None else enabled
        self._bar = None

    def log(self, message: str) -> None:
        if self._bar is not None:
            self._bar.console.print(message, markup=False, highlight=False)
        else:
            print(message, file=self.stream, flush=True)

    def stage(self, title: str, total: int) -> "Progress":
        self.title, self.total, self.done, self.t0 = title, total, 0, time.perf_counter()
        if self.tty and total:
            self._bar = RichProgress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                     TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                                     console=Console(file=self.stream, force_terminal=True), transient=False)
            self._bar.start()
            self._task = self._bar.add_task(title, total=total)
        elif total:         # at once, not only at the first result (which may take a while)
            print(f"{title}: [0/{total}] started", file=self.stream, flush=True)
        return self

    def advance(self, message: str) -> None:
        self.done += 1
        if self._bar is not None:
            self._bar.advance(self._task)
            return
        now = time.perf_counter()
        elapsed = now - self.t0
        # the ETA clock starts at the first result: the time before it (worker start-up, a cold
        # kernel compile) is not a per-configuration cost (rich's bar estimates the same way)
        if self.done == 1:
            self.t_first = now
            eta = "ETA after the next result"
        else:
            eta = f"ETA {(now - self.t_first) / (self.done - 1) * (self.total - self.done):.0f} s"
        print(f"{self.title}: [{self.done}/{self.total}] {message}  (elapsed {elapsed:.1f} s, {eta})",
              file=self.stream, flush=True)

    def end(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None


# --- the study ---------------------------------------------------------------------------------
@dataclass
class StudyRun:
    result: StudyResult
    out_dir: Path
    csv_path: Path
    report_path: Path
    figures: dict[str, Path]
    evaluated_now: int
    fatigue_now: int
    wall_s: float


def make_executor(workers: int | None = None, scheduler: str | None = None):
    if workers is not None and workers < 1:
        raise UserError(f"--workers must be at least 1, got {workers}")
    return DaskExecutor(scheduler) if scheduler else LocalExecutor(workers)


def _sim_task(spec: StudySpec, out_dir: Path, cfg, total: int, load_case: dict | None = None,
              cases: list | None = None) -> dict:
    # load_case: the reference configuration's trajectory, shared by all (reference_trajectory);
    # cases: [(LoadCase, overrides)] of a study of several load cases (reference_load_cases)
    run = f"runs/{run_name(cfg.c, total)}"
    task = dict(c=cfg.c, params=cfg.params, overrides={**spec.overrides(cfg.params), **(load_case or {})},
                robot_path=str(spec.robot_path) if spec.robot_path else None, out_dir=str(out_dir),
                mcap=run, cycles=spec.cycles, rate_hz=spec.rate_hz,
                warmup_cycles=spec.warmup_cycles, settle_tol_m=spec.settle_tol_m)
    if cases:       # runs/cNN/<case>.mcap
        task["mcap"] = run.removesuffix(".mcap")
        task["cases"] = [dict(name=case.name, share=case.share, overrides=over, mcap=f"{task['mcap']}/{case.name}.mcap")
                         for case, over in cases]
    return task


def _fatigue_task(spec: StudySpec, out_dir: Path, r, stored: dict) -> dict:
    task = dict(c=r.c, out_dir=str(out_dir), mcap=r.mcap, point_materials=stored["point_materials"],
                angles_deg=list(spec.angles_deg), haigh=spec.haigh, miner=spec.miner)
    if stored.get("cases"):     # several load cases: their duty-cycle mix
        task["cases"] = [dict(name=c["name"], share=c["share"], mcap=c["mcap"]) for c in stored["cases"]]
    return task


def _run_stage(executor, fn, tasks: list[dict], progress: Progress, title: str, on_result,
               describe) -> None:
    progress.stage(title, len(tasks))
    try:
        for task, result, exc in executor.map_unordered(fn, tasks):
            if exc is not None:        # the worker failed outside fn's own error handling
                result = dict(c=task["c"], params=task.get("params"), status=error_status(exc))
            on_result(task, result)
            progress.advance(describe(result))
    finally:
        progress.end()


def _describe_sim(r: dict) -> str:
    if r["status"] != "ok":
        return f"c={r['c']} {r['status']}"
    return f"c={r['c']} ok: mass {r['mass_kg']:.4g} kg, J_osc {r['J_osc_m'] * 1e3:.4g} mm ({r['wall_s']:.1f} s)"


def _describe_fatigue(r: dict) -> str:
    if r["status"] != "ok":
        return f"c={r['c']} {r['status']}"
    life = r["lifetime_s"]
    return f"c={r['c']} lifetime {'infinite' if math.isinf(life) else f'{life / 3600:.4g} h'} ({r['critical_point']})"


def run_study(spec: StudySpec, out_dir, *, workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, progress: Progress | None = None,
              evaluate_fn: Callable = _evaluate.evaluate, fatigue_fn: Callable = _fatigue.fatigue_task,
              mass_fn: Callable | None = None, validate: bool = True, figures: bool = True,
              rerun: str | None = None) -> StudyRun:
    """Run (or resume) a study into out_dir and write results.csv, figures/ and report.md.

    evaluate_fn(task) -> row and fatigue_fn(task) -> row run in the workers (module-level
    functions, so they pickle); mass_fn(robot_path, overrides) -> m_0 runs here.
    rerun: stream the study live to a rerun viewer ("spawn" or an address, see review.live);
    it is fed here, in this process, as rows are committed (workers never touch the viewer).
    """
    t0 = time.perf_counter()
    progress = progress or Progress()
    out_dir = Path(out_dir)
    mass_fn = mass_fn or _evaluate.reference_mass
    if validate:
        validate_spec(spec)
    configs = grid(spec)
    if configs and all(c.skipped_by is not None for c in configs):
        # before DIR is touched: a study with nothing to simulate has no results to write
        rules = sorted({c.skipped_by for c in configs})
        raise UserError(f"study {spec.name!r}: the constraints exclude all {len(configs)} configurations "
                        f"({'; '.join(repr(r) for r in rules)}): nothing to simulate")
    executor = make_executor(workers, scheduler)
    live = None
    if rerun is not None:        # before DIR is touched: a bad address or no viewer leaves no study behind

        live = LiveStudyLogger(rerun, name=spec.name)
    try:
        check_writable(out_dir)
        out = _run_study(spec, out_dir, configs, executor, resume, progress, evaluate_fn, fatigue_fn, mass_fn,
                         figures, live, t0)
    except BaseException:
        if live is not None:
            try:
                live.close()        # flush what was streamed; the study's own error is the one to report
            except Exception:
                pass
        raise
    if live is not None:
        live.close(out_dir)         # the complete overview, from results.csv
    return out


def _run_study(spec, out_dir, configs, executor, resume, progress, evaluate_fn, fatigue_fn, mass_fn, figures,
               live, t0) -> StudyRun:
    def put_config(row: dict) -> None:
        store.put_config(row)
        if live is not None:
            live.configuration(row)

    def put_fatigue(row: dict) -> None:
        store.put_fatigue(row)
        if live is not None:
            live.fatigue(row)

    with executor:       # connect first: an unreachable scheduler leaves no study behind
        store = StudyStore.open(out_dir, spec.spec_hash(), spec.canonical, resume=resume)
        try:
            for stale in (out_dir / "runs").glob("**/.*.part"):    # from a run killed while writing its MCAP
                stale.unlink(missing_ok=True)
            m0 = store.get_meta("m0_kg")
            if m0 is None:
                robot = str(spec.robot_path) if spec.robot_path else None
                m0 = mass_fn(robot, spec.reference_overrides())
                store.set_meta("m0_kg", repr(float(m0)))
            m0 = float(m0)
            if live is not None:
                live.m0_kg = m0          # known only now (from the store, or computed once)
            done = store.configs()
            if live is not None:         # a resumed study: what is already committed
                for row in done.values():
                    live.configuration(row)
                for row in store.fatigue().values():
                    live.fatigue(row)
            for cfg in configs:
                if cfg.skipped_by is not None and cfg.c not in done:
                    put_config(dict(c=cfg.c, params=cfg.params, status="skipped",
                                    note=f"constraint {cfg.skipped_by}"))
            pending = [cfg for cfg in configs if cfg.skipped_by is None and cfg.c not in done]
            load_case, cases = {}, None
            if pending and spec.multi_case:
                cases = reference_load_cases(spec, out_dir, resume=resume)
            elif pending:
                load_case = reference_trajectory(spec, out_dir, resume=resume)
            todo = [_sim_task(spec, out_dir, cfg, len(configs), load_case, cases) for cfg in pending]
            n_skip = sum(c.skipped_by is not None for c in configs)
            progress.log(f"study {spec.name!r}: {len(configs)} configurations, {n_skip} skipped by "
                         f"constraints, {len(configs) - n_skip - len(todo)} already done, {len(todo)} to simulate"
                         + (f", on {executor.description}" if todo else ""))
            _run_stage(executor, evaluate_fn, todo, progress, "simulate",
                       lambda task, row: put_config(row), _describe_sim)
            stored = store.configs()
            result = assemble(spec, configs, stored, store.fatigue(), m0)
            have = store.fatigue()
            ftasks = [_fatigue_task(spec, out_dir, r, stored[r.c]) for r in result.candidates if r.c not in have]
            if ftasks:
                progress.log(f"Pareto candidates: {', '.join(str(r.c) for r in result.candidates)}; "
                             f"fatigue (Algorithm 2) on {len(ftasks)}")
            _run_stage(executor, fatigue_fn, ftasks, progress, "fatigue",
                       lambda task, row: put_fatigue(row), _describe_fatigue)
            result = assemble(spec, configs, store.configs(), store.fatigue(), m0)
        finally:
            store.close()
    csv_path = write_csv(result, out_dir / "results.csv")
    figs = {}
    if figures:
        # why: figures loads matplotlib; this module must stay light
        from flexrobot_sim.study.figures import write_figures

        figs = write_figures(result, out_dir / "figures")

    report_path = write_report(result, out_dir / "report.md", figs, out_dir)
    return StudyRun(result, out_dir, csv_path, report_path, figs, len(todo), len(ftasks),
                    time.perf_counter() - t0)

