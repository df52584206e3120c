"""`flexrobot study [STUDY.yaml] -o DIR [--workers N] [--scheduler tcp://HOST:PORT] [--resume] [--rerun [ADDR]]`."""

import errno
import signal
import sqlite3
import sys
from pathlib import Path

from flexrobot_common.output_file import OutputError, refuse_inputs
from flexrobot_sim.review.live import SPAWN, add_rerun_argument
from flexrobot_sim.study.report import describe_design
from flexrobot_sim.study.runner import run_study
from flexrobot_sim.study.spec import load_study
from flexrobot_sim.study.store import DB_NAME


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "study", help="design study: grid -> simulations -> Pareto front -> candidate lifetimes -> design",
        description="Run the design study of the paper's Algorithm 1 and section 5: simulate every "
        "configuration of the parameter grid on the representative load case, find the Pareto front of "
        "mass change J_m and end-effector oscillation J_osc, estimate the fatigue lifetime of the "
        "candidates and choose the lightest one that lasts the required life. Results are committed "
        "to DIR/study.sqlite as they finish; DIR/results.csv, DIR/report.md and DIR/figures/ at the end.")
    p.add_argument("study", nargs="?", default=None, metavar="STUDY.yaml",
                   help="study file (default: the shipped config/study.yaml, the paper's section 5)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="study directory")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: the machine's cores)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on this Dask distributed scheduler instead of a local pool")
    p.add_argument("--resume", action="store_true",
                   help="continue the study in DIR (same study only): run only what is missing")
    add_rerun_argument(p)
    p.set_defaults(func=run)


# a disk that is full, read-only or failing (the store's SQLite reports these as OperationalError)
_WRITE_FAILURES = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO}


def _sigterm(signum, frame):
    raise KeyboardInterrupt


def run(args) -> int:
    spec = load_study(args.study)
    if args.rerun not in (None, SPAWN):
        # why: sinks loads rerun; this module must stay light
        from flexrobot_sim.review.sinks import check_viewer, grpc_url

        check_viewer(grpc_url(args.rerun))     # before any worker starts: seconds, not a hang
    for name in (DB_NAME, "results.csv", "report.md"):       # what the study writes into DIR
        refuse_inputs(Path(args.output) / name, "-o", [args.study])
    previous = signal.signal(signal.SIGTERM, _sigterm)   # a kill ends like Ctrl-C: workers stopped
    try:
        done = run_study(spec, args.output, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                         rerun=args.rerun)
    except KeyboardInterrupt:
        print(f"flexrobot study: interrupted; finished configurations are saved in {args.output}; "
              f"rerun with --resume to continue", file=sys.stderr)
        raise
    except (sqlite3.OperationalError, OSError) as exc:
        if isinstance(exc, OSError) and exc.errno not in _WRITE_FAILURES:
            raise                         # not a full or failing disk: run_command names it
        if isinstance(exc, OSError) and exc.filename is not None and not isinstance(exc.filename, int):
            what = repr(str(exc.filename))
        else:
            what = f"the study in {str(args.output)!r}"
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise OutputError(f"cannot write {what}: {reason}; finished configurations are saved, rerun "
                          f"with --resume when there is room") from None
    finally:
        signal.signal(signal.SIGTERM, previous)
    res = done.result
    print(f"study {spec.name!r}: {res.counts.get('ok', 0)} simulated, {res.counts.get('skipped', 0)} skipped, "
          f"{res.counts.get('error', 0)} failed; Pareto candidates: "
          f"{', '.join(str(r.c) for r in res.candidates) or 'none'} ({done.wall_s:.1f} s, "
          f"{done.evaluated_now} simulated now)")
    print_outcome(res, describe_design, done, "results")
    return 0


def print_outcome(res, describe, done, table: str) -> None:
    """The chosen design, the reason and where the report and table are (study and optimize)."""
    if res.chosen is not None:
        r = res.chosen
        life = "infinite" if r.lifetime_h == float("inf") else f"{r.lifetime_h:.4g} h"
        print(f"chosen design: {describe(res, r)}: mass {r.mass_kg:.4f} kg, J_m {r.J_m_percent:+.2f} %, "
              f"J_osc {r.J_osc_m * 1e3:.4g} mm, lifetime {life}")
    else:
        print("chosen design: none")
    print(f"reason: {res.reason}")
    print(f"report: {done.report_path}")
    print(f"{table}: {done.csv_path}")
