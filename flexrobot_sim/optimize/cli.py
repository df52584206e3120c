"""`flexrobot optimize STUDY.yaml -o DIR [--trials N] [--workers N] [--scheduler tcp://HOST:PORT]
[--resume] [--seed S] [--compare GRID_DIR]`."""

import signal
import sys
from pathlib import Path

from flexrobot_common.output_file import refuse_inputs
from flexrobot_sim.optimize.report import describe_trial
from flexrobot_sim.optimize.search import run_optimize
from flexrobot_sim.optimize.space import load_optimize
from flexrobot_sim.study.cli import print_outcome
from flexrobot_sim.study.store import DB_NAME


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "optimize", help="design optimisation: multi-objective search (TPE or NSGA-II) with the lifetime as a constraint",
        description="Search the parameter space of the study file's `optimize:` section (continuous, stepped "
        "or categorical parameters) for the Pareto front of mass change J_m and end-effector oscillation J_osc "
        "(optionally the lifetime as a third, maximised objective) with optuna's multi-objective TPE (or "
        "NSGA-II, optimize.sampler), on the study's load case; every trial's fatigue lifetime is estimated and "
        "must meet the required life (optimize.required_life_h, 0: none). Trials are "
        "committed to DIR/study.sqlite and DIR/optuna.sqlite as they finish (--resume continues a killed run); "
        "DIR/trials.csv, DIR/report.md and DIR/figures/ at the end.")
    p.add_argument("study", metavar="STUDY.yaml", help="study file with an optimize: section")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="optimisation directory")
    p.add_argument("--trials", type=int, default=None, metavar="N",
                   help="simulations to run in total (default: optimize.trials of the file, else 100)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes, also the points asked per batch (default: the machine's cores)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on this Dask distributed scheduler instead of a local pool")
    p.add_argument("--resume", action="store_true", help="continue the optimisation in DIR (same file and seed)")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="sampler seed (default: optimize.seed, else 0)")
    p.add_argument("--compare", default=None, metavar="GRID_DIR",
                   help="a `flexrobot study` directory whose front is overlaid and compared by hypervolume")
    p.set_defaults(func=run)


def _sigterm(signum, frame):
    raise KeyboardInterrupt


def run(args) -> int:
    spec = load_optimize(args.study)
    for name in (DB_NAME, "optuna.sqlite", "trials.csv", "report.md"):       # what the search writes into DIR
        refuse_inputs(Path(args.output) / name, "-o", [args.study])
    previous = signal.signal(signal.SIGTERM, _sigterm)   # a kill ends like Ctrl-C: workers stopped
    try:
        done = run_optimize(spec, args.output, trials=args.trials, workers=args.workers, scheduler=args.scheduler,
                            resume=args.resume, seed=args.seed, compare=args.compare)
    except KeyboardInterrupt:
        print(f"flexrobot optimize: interrupted; finished trials are saved in {args.output}; "
              f"rerun with --resume to continue", file=sys.stderr)
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
    res = done.result
    print(f"optimize {spec.study.name!r}: {len(res.simulated)} trials ({res.counts.get('ok', 0)} ok, "
          f"{res.counts.get('error', 0)} failed, {res.counts.get('skipped', 0)} pruned by constraints), "
          f"{sum(r.feasible for r in res.rows)} feasible, {len(res.candidates)} Pareto-optimal "
          f"({done.wall_s:.1f} s, {done.evaluated_now} simulated now)")
    print_outcome(res, describe_trial, done, "trials")
    return 0
