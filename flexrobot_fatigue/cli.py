"""`flexrobot fatigue INPUT`: lifetime of every critical point of a stress series (Algorithm 2).

INPUT is a CSV with the header t,sigma,tau (s, Pa, Pa) or an MCAP recorded by flexrobot (stress
topic /flexrobot/stress). The material of a point is --material if given, else the one the MCAP's
flexrobot.points metadata names for it, else S355. Heavy imports happen in run() so that
`flexrobot --help` stays quick.
"""

import argparse
import json
import math
import sys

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
    p.add_argument("input", metavar="INPUT",
                   help="a .csv with the header t,sigma,tau (s, Pa, Pa), or an .mcap recorded by flexrobot")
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
    p.add_argument("--json", action="store_true",
                   help='print {"points": [{"name", "damage", "critical_angle_deg", "t_task_s", '
                   '"lifetime_h" (null when infinite), "cycles"}]}')
    p.add_argument("--allow-truncated", action="store_true",
                   help="analyse the intact part of a truncated MCAP instead of failing")
    p.set_defaults(func=run)
    return p


def load_series(path: str, *, allow_truncated: bool = False):
    """StressSeries from a CSV or an MCAP (decided by the extension, else by the MCAP magic)."""
    from pathlib import Path

    from .csv_input import read_stress_csv
    from .errors import UserError
    from .replay import is_mcap, read_stress_series

    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".csv":
        return read_stress_csv(p)
    if suffix == ".mcap" or is_mcap(p):
        return read_stress_series(p, allow_truncated=allow_truncated)
    if not p.exists():
        raise UserError(f"input file {path!r} not found")
    raise UserError(f"input {path!r} must be a .csv (t,sigma,tau) or an .mcap file")


def analyse_series(series, *, materials_path=None, material=None, angles_deg=None, haigh="fkm",
                   miner="original"):
    """[(point name, material name, PointLifetime)] for every point of a StressSeries."""
    from .errors import UserError
    from .lifetime import analyse_point
    from .material import DEFAULT_MATERIAL, load_materials

    materials = load_materials(materials_path)
    out = []
    for j, point in enumerate(series.point_names):
        name = material or series.point_materials.get(point) or DEFAULT_MATERIAL
        if name not in materials:
            where = "--material" if material else f"point {point!r}"
            raise UserError(f"unknown material {name!r} for {where} (known: {', '.join(sorted(materials))})")
        res = analyse_point(series.t_s, series.sigma_pa[:, j], series.tau_pa[:, j], materials[name],
                            name=point, angles_deg=angles_deg, haigh=haigh, miner=miner)
        if not math.isfinite(res.damage):
            raise UserError(f"point {point!r}: the mean stress on the {res.critical_angle_deg:g} deg plane "
                            f"reaches R_m, so the {haigh} Haigh diagram allows no amplitude (static failure)")
        out.append((point, name, res))
    return out


def to_json(results) -> dict:
    """The --json document: {"points": [...]}, lifetime_h null when infinite."""
    return {"points": [{
        "name": point,
        "damage": float(r.damage),
        "critical_angle_deg": float(r.critical_angle_deg),
        "t_task_s": float(r.t_task_s),
        "lifetime_h": None if math.isinf(r.lifetime_s) else float(r.lifetime_h),
        "cycles": float(r.cycles),
    } for point, _, r in results]}


def print_table(results, title: str) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    table = Table(title=escape(title), title_justify="left")
    for col, justify in (("point", "left"), ("material", "left"), ("damage D", "right"),
                         ("critical angle [deg]", "right"), ("cycles", "right"), ("t_task [s]", "right"),
                         ("lifetime [h]", "right")):
        table.add_column(escape(col), justify=justify, no_wrap=True)
    for point, material, r in results:
        life = "infinite" if math.isinf(r.lifetime_s) else f"{r.lifetime_h:.4g}"
        table.add_row(escape(point), escape(material), f"{r.damage:.4g}", f"{r.critical_angle_deg:g}", f"{r.cycles:g}",
                      f"{r.t_task_s:.6g}", life)
    Console(width=None if sys.stdout.isatty() else 160).print(table)


def run(args) -> int:
    """Analyse INPUT and print the table (or the JSON object); UserError on bad input."""
    from .cutting_plane import parse_angles
    from .haigh import haigh_code
    from .woehler import miner_code

    haigh_code(args.haigh)      # fail on a bad option before reading a large input
    miner_code(args.miner)
    angles = parse_angles(args.angles)
    series = load_series(args.input, allow_truncated=args.allow_truncated)
    if series.truncated:
        print(f"flexrobot: warning: {args.input} is truncated; analysed the intact part: "
              f"{series.messages_read} stress messages, {series.duration_s:.3f} s", file=sys.stderr)
    results = analyse_series(series, materials_path=args.materials, material=args.material, angles_deg=angles,
                             haigh=args.haigh, miner=args.miner)
    if args.json:
        print(json.dumps(to_json(results), allow_nan=False))
    else:
        print_table(results, f"Fatigue lifetime of {args.input}\nHaigh {args.haigh}, Miner {args.miner}, "
                             f"{angles.size} cutting planes {angles[0]:g}..{angles[-1]:g} deg")
    return 0


def main(argv=None) -> int:
    """Standalone entry (`python -m flexrobot_fatigue.cli fatigue INPUT ...`), same contract as flexrobot."""
    from .errors import UserError

    parser = argparse.ArgumentParser(prog="flexrobot")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"flexrobot: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
