"""`flexrobot fatigue INPUT`: lifetime of every critical point of a stress series (Algorithm 2).

INPUT is a CSV with the header t,sigma,tau (s, Pa, Pa) or an MCAP recorded by flexrobot (stress
topic /flexrobot/stress). The material of a point is --material if given, else the one the MCAP's
flexrobot.points metadata names for it, else S355. An MCAP that marks its task cycles is analysed
as the periodic steady state of its last cycle (--no-periodic: the whole history), a CSV as a
history (--periodic: as one period); every point is also checked against R_e and R_m
(series_analysis). Heavy imports happen in run() so that
`flexrobot --help` stays quick.
"""

import argparse
import json
import math
import sys
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from flexrobot_common.command import run_command, stdout_closed
from flexrobot_common.errors import UserError
from flexrobot_common.human import seconds_text
from flexrobot_common.user_file import MAX_RECORDING_BYTES, MAX_TABLE_BYTES, checked_regular_file

from .cli_cases import run_cases
from .csv_input import read_stress_csv
from .cutting_plane import parse_angles
from .haigh import haigh_code
from .material import DEFAULT_MATERIAL, load_materials
from .periodic import cycle_windows
from .replay import is_mcap, read_stress_series
from .series_analysis import analyse
from .woehler import miner_code

DEFAULT_ANGLES = "0:180:1"


def register(subparsers) -> argparse.ArgumentParser:
    """Add the `fatigue` subcommand to the `flexrobot` command's subparsers."""
    p = subparsers.add_parser(
        "fatigue",
        help="fatigue lifetime of critical points from a stress CSV or a flexrobot MCAP",
        description="Estimate the fatigue damage and lifetime of each critical point by the critical "
        "cutting plane, rainflow counting (ASTM E1049-85), Tresca, the Haigh diagram, a synthetic "
        "Woehler line and Palmgren-Miner (paper section 4, Algorithm 2).",
    )
    p.add_argument("input", metavar="INPUT", nargs="?",
                   help="a .csv with the header t,sigma,tau (s, Pa, Pa), or an .mcap recorded by flexrobot")
    p.add_argument("--case", action="append", default=[], metavar="FILE:SHARE",
                   help="instead of INPUT: a load case and its share of the operating time (repeat; shares sum "
                   "to 1); lifetime = 1 / max over points of sum share_i D_i / t_i (README, Load cases)")
    p.add_argument("--materials", metavar="FILE",
                   help="materials YAML (top-level 'materials:' name -> E, G, density, R_m, R_e, sigma_W, "
                   "M_sigma, k, N_D, source; SI units); default: the shipped config/materials.yaml")
    p.add_argument("--material", metavar="NAME",
                   help="material for every point (default: as the MCAP names it per point, else S355)")
    p.add_argument("--angles", metavar="START:STOP:STEP", default=DEFAULT_ANGLES,
                   help=f"cutting plane angles in degrees, stop exclusive (default {DEFAULT_ANGLES}: 180 planes)")
    p.add_argument("--haigh", metavar="METHOD", default="fkm",
                   help="Haigh diagram: fkm (four regions with M_sigma, default) or goodman")
    p.add_argument("--miner", metavar="VARIANT", default="original",
                   help="Woehler line below the endurance amplitude: original (no damage, default), "
                   "elementary (slope k) or haibach (slope 2k-1)")
    p.add_argument("--periodic", action=argparse.BooleanOptionalAction, default=None,
                   help="count the last complete task cycle as the periodic steady state (damage per cycle, "
                   "lifetime = t_cycle / D_cycle); default: on for an MCAP that marks its task cycles, off for "
                   "a CSV (with --periodic a CSV is taken as exactly one period); --no-periodic counts the "
                   "whole history once, the residue as half cycles")
    p.add_argument("--json", action="store_true",
                   help='print {"periodic", "t_cycle_s", "task_cycles", "transient_change", "warnings", '
                   '"points": [{"name", "material", "damage", "critical_angle_deg", "t_task_s", '
                   '"lifetime_h" (null when infinite), "cycles", "sigma_v_max_pa", "static" (ok, yields, fails)}]}')
    p.add_argument("--allow-truncated", action="store_true",
                   help="analyse the intact part of a truncated MCAP instead of failing")
    p.set_defaults(func=run)
    return p


def load_series(path: str, *, allow_truncated: bool = False):
    """StressSeries from a CSV or an MCAP (decided by the extension, else by the MCAP magic)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if p.exists():     # a device or FIFO would be read for ever: refuse it (a missing file: below)
        checked_regular_file(p, "input", max_bytes=MAX_TABLE_BYTES if suffix == ".csv" else MAX_RECORDING_BYTES)
    if suffix == ".csv":
        return read_stress_csv(p)
    if suffix == ".mcap" or is_mcap(p):
        return read_stress_series(p, allow_truncated=allow_truncated)
    if not p.exists():
        raise UserError(f"input file {path!r} not found")
    raise UserError(f"input {path!r} must be a .csv (t,sigma,tau) or an .mcap file")


def analyse_series(series, *, materials_path=None, material=None, angles_deg=None, haigh="fkm",
                   miner="original", periodic: bool = False):
    """series_analysis.SeriesAnalysis of every point of a StressSeries (periodic: the last task
    cycle as the steady state, else the whole history)."""
    materials = load_materials(materials_path)
    chosen = {}
    for point in series.point_names:
        name = material or series.point_materials.get(point) or DEFAULT_MATERIAL
        if name not in materials:
            where = "--material" if material else f"point {point!r}"
            raise UserError(f"unknown material {name!r} for {where} (known: {', '.join(sorted(materials))})")
        chosen[point] = materials[name]
    return analyse(series, chosen, periodic=periodic, angles_deg=angles_deg, haigh=haigh, miner=miner)


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def to_json(analysis) -> dict:
    """The --json document (see --json's help), lifetime_h null when infinite; damage and
    sigma_v_max_pa null when they overflow (stresses near the float limit, a static failure)."""
    return {
        "periodic": analysis.periodic,
        "t_cycle_s": analysis.t_cycle_s,
        "task_cycles": analysis.task_cycles,
        "transient_change": analysis.transient_change,
        "warnings": analysis.warnings(),
        "points": [{
            "name": pr.point,
            "material": pr.material,
            "damage": _finite(r.damage),
            "critical_angle_deg": float(r.critical_angle_deg),
            "t_task_s": float(r.t_task_s),
            "lifetime_h": None if math.isinf(r.lifetime_s) else float(r.lifetime_h),
            "cycles": float(r.cycles),
            "sigma_v_max_pa": _finite(pr.static.sigma_v_max_pa),
            "static": pr.static.verdict,
        } for pr in analysis.points for r in (pr.result,)]}


def print_table(analysis, title: str) -> None:
    table = Table(title=escape(title), title_justify="left")
    for col, justify in (("point", "left"), ("material", "left"),
                         ("damage D per cycle" if analysis.periodic else "damage D", "right"),
                         ("critical angle [deg]", "right"), ("cycles", "right"),
                         ("t_cycle [s]" if analysis.periodic else "t_task [s]", "right"),
                         ("lifetime [h]", "right"), ("max von Mises [MPa]", "right")):
        table.add_column(escape(col), justify=justify, no_wrap=True)
    for pr in analysis.points:
        r = pr.result
        life = "infinite" if math.isinf(r.lifetime_s) else f"{r.lifetime_h:.4g}"
        if pr.static.verdict != "ok":
            life += " (fails statically)" if pr.static.verdict == "fails" else " (yields)"
        table.add_row(escape(pr.point), escape(pr.material), f"{r.damage:.4g}", f"{r.critical_angle_deg:g}",
                      f"{r.cycles:g}", seconds_text(r.t_task_s), life, f"{pr.static.sigma_v_max_pa * 1e-6:.4g}")
    console = Console(width=None if sys.stdout.isatty() else 160)
    console.on_broken_pipe = stdout_closed      # `| head`: exit 141 like every command, not rich's exit 1
    console.print(table)


def run(args) -> int:
    """Analyse INPUT and print the table (or the JSON object); UserError on bad input."""
    haigh_code(args.haigh)      # fail on a bad option before reading a large input
    miner_code(args.miner)
    angles = parse_angles(args.angles)
    if bool(args.case) == (args.input is not None):
        raise UserError("give either INPUT or one or more --case FILE:SHARE")
    if args.case:
        return run_cases(args, angles, load=load_series, analyse=analyse_series)
    series = load_series(args.input, allow_truncated=args.allow_truncated)
    if series.truncated:
        print(f"flexrobot: warning: {args.input} is truncated; analysed the intact part: "
              f"{series.messages_read} stress messages, {series.duration_s:.3f} s", file=sys.stderr)
    # the default: periodic when the run marks a complete task cycle (a CSV never does)
    if args.periodic is None:
        periodic = series.cycle_end_s is not None and bool(cycle_windows(series.t_s, series.cycle_end_s))
    else:
        periodic = args.periodic
    analysis = analyse_series(series, materials_path=args.materials, material=args.material, angles_deg=angles,
                              haigh=args.haigh, miner=args.miner, periodic=periodic)
    for line in analysis.warnings():
        print(f"flexrobot: warning: {line}", file=sys.stderr)
    if args.json:
        print(json.dumps(to_json(analysis), allow_nan=False))
    else:
        how = (f"periodic steady state of the last task cycle (t_cycle {seconds_text(analysis.t_cycle_s)} s)" if periodic
               else "whole history, residue as half cycles")
        print_table(analysis, f"Fatigue lifetime of {args.input}: {how}\nHaigh {args.haigh}, Miner {args.miner}, "
                              f"{angles.size} cutting planes {angles[0]:g}..{angles[-1]:g} deg")
    return 0


def main(argv=None) -> int:
    """Standalone entry (`python -m flexrobot_fatigue.cli fatigue INPUT ...`), same contract as flexrobot."""
    parser = argparse.ArgumentParser(prog="flexrobot")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return run_command(args.func, args)


if __name__ == "__main__":
    sys.exit(main())
