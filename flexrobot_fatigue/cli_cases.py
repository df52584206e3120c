"""`flexrobot fatigue --case FILE:SHARE ...`: the lifetime of a duty cycle of several load cases.

Each FILE is analysed as `flexrobot fatigue FILE` would (an MCAP marking its task cycles as the
periodic steady state, a CSV as a history; --periodic / --no-periodic apply to all), then the
cases are mixed point by point with duty_cycle.mixed_lifetime.  Points are matched by name; when
every case holds one point (a CSV names its point after the file), those are the same point.
"""

from __future__ import annotations

import json
import math
import sys

from flexrobot_common.errors import UserError

from .duty_cycle import CaseShare, check_shares, damage_rate_per_s, mixed_lifetime, parse_case_argument
from .periodic import cycle_windows


def analyse_cases(case_args, load_series, analyse_series, *, materials_path=None, material=None, angles_deg=None,
                  haigh="fkm", miner="original", periodic=None, allow_truncated=False) -> dict:
    """The --json document of a duty cycle: per case its analysis summary, per point the mix.
    load_series(path, allow_truncated=) and analyse_series(series, ...): flexrobot_fatigue.cli's."""
    parsed = [parse_case_argument(c) for c in case_args]
    check_shares([CaseShare(p, s) for p, s in parsed], "--case")
    cases = []
    for path, share in parsed:
        series = load_series(path, allow_truncated=allow_truncated)
        per = (series.cycle_end_s is not None and bool(cycle_windows(series.t_s, series.cycle_end_s))
               if periodic is None else periodic)
        analysis = analyse_series(series, materials_path=materials_path, material=material, angles_deg=angles_deg,
                                  haigh=haigh, miner=miner, periodic=per)
        cases.append((path, share, analysis))
    single = all(len(a.points) == 1 for _, _, a in cases)
    names = [cases[0][2].points[0].point] if single else [pr.point for pr in cases[0][2].points]
    points = []
    for name in names:
        rows = []
        for path, share, analysis in cases:
            found = analysis.points[0] if single else next((pr for pr in analysis.points if pr.point == name), None)
            if found is None:
                raise UserError(f"--case {path}: it has no point {name!r} (points: "
                                f"{', '.join(pr.point for pr in analysis.points)})")
            rows.append((path, share, found))
        shares = [s for _, s, _ in rows]
        lifetimes = [pr.result.lifetime_s for _, _, pr in rows]
        life = mixed_lifetime(shares, lifetimes)
        points.append({"name": name, "lifetime_s": life, "damage_rate_per_s": damage_rate_per_s(shares, lifetimes),
                       "cases": [{"input": path, "share": share, "material": pr.material, "damage": pr.result.damage,
                                  "t_s": pr.result.t_task_s, "lifetime_s": pr.result.lifetime_s}
                                 for path, share, pr in rows]})
    critical = min(points, key=lambda p: p["lifetime_s"])
    return {"cases": [{"input": p, "share": s, "periodic": a.periodic, "warnings": a.warnings()} for p, s, a in cases],
            "points": points, "lifetime_s": critical["lifetime_s"], "critical_point": critical["name"]}


def _h(seconds: float):
    return None if math.isinf(seconds) else seconds / 3600.0


def to_json(doc: dict) -> dict:
    """Hours for the JSON output (null when infinite), like `flexrobot fatigue --json`."""
    out = {"cases": doc["cases"], "critical_point": doc["critical_point"], "lifetime_h": _h(doc["lifetime_s"]),
           "points": []}
    for p in doc["points"]:
        out["points"].append({"name": p["name"], "lifetime_h": _h(p["lifetime_s"]),
                              "damage_rate_per_h": p["damage_rate_per_s"] * 3600.0,
                              "cases": [{**{k: c[k] for k in ("input", "share", "material", "damage", "t_s")},
                                         "lifetime_h": _h(c["lifetime_s"])} for c in p["cases"]]})
    return out


def run_cases(args, angles, *, load, analyse) -> int:
    """`flexrobot fatigue --case ...` (load, analyse: cli.load_series and cli.analyse_series, passed
    in because cli imports this module)."""
    doc = analyse_cases(args.case, load, analyse, materials_path=args.materials, material=args.material, angles_deg=angles,
                        haigh=args.haigh, miner=args.miner, periodic=args.periodic,
                        allow_truncated=args.allow_truncated)
    for case in doc["cases"]:
        for line in case["warnings"]:
            print(f"flexrobot: warning: {case['input']}: {line}", file=sys.stderr)
    if args.json:
        print(json.dumps(to_json(doc), allow_nan=False))
        return 0
    print("Duty cycle: " + ", ".join(f"{c['input']} {100 * c['share']:g} %" for c in doc["cases"]))
    print(f"  {'point':<20} {'lifetime [h]':>14}   per case: lifetime alone [h]")
    for p in doc["points"]:
        alone = ", ".join("inf" if math.isinf(c["lifetime_s"]) else f"{c['lifetime_s'] / 3600:.4g}" for c in p["cases"])
        life = "infinite" if math.isinf(p["lifetime_s"]) else f"{p['lifetime_s'] / 3600:.4g}"
        print(f"  {p['name']:<20} {life:>14}   {alone}")
    life = "infinite" if math.isinf(doc["lifetime_s"]) else f"{doc['lifetime_s'] / 3600:.4g} h"
    print(f"lifetime of the mix: {life} (critical point {doc['critical_point']})")
    return 0
