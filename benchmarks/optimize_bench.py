"""Optimiser vs grid benchmark (issue 14): the default robot with four parameters, wall
thicknesses t1, t2 in [1, 6] mm and tube edges a1, a2 in [25, 45] mm.

    nice -n 19 .venv/bin/python benchmarks/optimize_bench.py [-o DIR] [--trials 200] [--workers 2]
        [--seed 1] [--population N] [--sampler tpe|nsga2] [--steps] [--grid-only] [--partial]

Reference: the full 6^4 grid (t in 1, 2, ..., 6 mm; a in 25, 29, ..., 45 mm: 1296 simulations)
through `flexrobot study`, cached in DIR/grid (rerunning the script resumes it, a finished grid
is reused). Then two searches through `flexrobot optimize`, each with at most --trials
simulations (resumed too; wall times in DIR/walls.json): the study file as it is, with its
required_life_h as a constraint of the search, into DIR/optimize, and the same file without the
life requirement (optimize.required_life_h 0) into DIR/optimize_nolife. Fronts are compared on
the hypervolume of the (J_m, J_osc) Pareto set, with the objectives normalised by the ideal and
nadir points of the union of both fronts and the reference point 1.1 in each
(flexrobot_sim.optimize.hypervolume).

The targets (>= 98 % of the grid's hypervolume within 200 trials, and at least one search design
that no grid design dominates) are checked on the two like-for-like pairs:
  (a) the constrained search's designs that meet the required life against the grid's designs
      that meet it;
  (b) every design of the unconstrained search against every grid design.
The constrained search's every design against every grid design is printed too (the figure of
before), but it is not like for like: the grid's all-designs front holds its lightest designs,
which break (lifetime 0 to a few hundred h), and the constrained search avoids them by design.

Of the grid, `flexrobot study` estimated the lifetime of its Pareto candidates only, so the
grid's feasible front for (a) is found by peeling: the front of the grid designs not known to
fail, the lifetime of each member without one estimated (the study's own fatigue_task on its
saved run, cached in DIR/grid_lifetimes.json), the failing ones dropped, until every member of
the front meets the required life. DIR/fronts.png shows the fronts.

Variants of the searches (each in its own DIR/optimize_<variant> and DIR/optimize_<variant>_nolife
with its own study files DIR/bench_<variant>[_nolife].yaml, the grid shared): --seed S (other than
1), --population N (TPE's random start-up trials, NSGA-II's population; the study default is 20),
--steps (manufacturable sizes: walls in 0.5 mm, edges in 1 mm steps, the range ends included),
--sampler (the default is flexrobot optimize's default; the other one names the variant). The
default searches are DIR/optimize and DIR/optimize_nolife.
"""

import argparse
import json
import math
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from flexrobot_sim.optimize.hypervolume import compare_fronts
from flexrobot_sim.optimize.space import DEFAULT_SAMPLER, SAMPLERS
from flexrobot_sim.study.pareto import pareto_mask
from flexrobot_sim.study.results import read_csv
from flexrobot_sim.study.spec import load_study

REPO = Path(__file__).resolve().parents[1]
FLEXROBOT = [sys.executable, "-m", "flexrobot_sim.cli"]
TARGET_HV = 0.98
T_MM = [1, 2, 3, 4, 5, 6]
A_MM = [25, 29, 33, 37, 41, 45]

STUDY_YAML = """\
# optimize_bench.py: four parameters of the default robot, grid (flexrobot study) and search
# (flexrobot optimize) in one file
study:
  name: bench-4-parameters
  parameters:
    - {{key: links.1.section.t, label: t1, unit: mm, values: {t}}}
    - {{key: links.2.section.t, label: t2, unit: mm, values: {t}}}
    - {{key: links.1.section.a, label: a1, unit: mm, values: {a}}}
    - {{key: links.2.section.a, label: a2, unit: mm, values: {a}}}
  reference: {{links.1.section.t: 0.004, links.2.section.t: 0.004,
              links.1.section.a: 0.035, links.2.section.a: 0.035}}
  fatigue: {{required_life_h: 20000}}
  optimize:
    trials: 200
    parameters:
      - {{key: links.1.section.t, label: t1, unit: mm, low: 0.001, high: 0.006{t_step}}}
      - {{key: links.2.section.t, label: t2, unit: mm, low: 0.001, high: 0.006{t_step}}}
      - {{key: links.1.section.a, label: a1, unit: mm, low: 0.025, high: 0.045{a_step}}}
      - {{key: links.2.section.a, label: a2, unit: mm, low: 0.025, high: 0.045{a_step}}}
{population}"""
STEP_T_M, STEP_A_M = 0.0005, 0.001          # --steps: 0.5 mm walls, 1 mm edges


def variant_name(seed: int, population: int | None, steps: bool, sampler: str = DEFAULT_SAMPLER,
                 life: bool = True) -> str:
    """'' for the default search, else e.g. 'pop10', 'seed2_steps', 'nsga2', 'seed3_nolife'."""
    parts = ([f"seed{seed}"] if seed != 1 else []) + ([f"pop{population}"] if population else []) + \
        (["steps"] if steps else []) + ([sampler] if sampler != DEFAULT_SAMPLER else []) + ([] if life else ["nolife"])
    return "_".join(parts)


def write_study(out: Path, variant: str = "", population: int | None = None, steps: bool = False,
                sampler: str = DEFAULT_SAMPLER, life: bool = True) -> Path:
    """DIR/bench[_variant].yaml; life=False: the same study with optimize.required_life_h 0 (no
    life requirement in the search; the grid's study.fatigue stays)."""
    path = out / (f"bench_{variant}.yaml" if variant else "bench.yaml")
    text = STUDY_YAML.format(t=[v / 1000 for v in T_MM], a=[v / 1000 for v in A_MM],
                             t_step=f", step: {STEP_T_M}" if steps else "",
                             a_step=f", step: {STEP_A_M}" if steps else "",
                             population=(f"    population: {population}\n" if population else "")
                             + (f"    sampler: {sampler}\n" if sampler != DEFAULT_SAMPLER else "")
                             + ("" if life else "    required_life_h: 0\n"))
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path


def run_cli(args: list[str], log: Path) -> float:
    """Run one flexrobot command (its progress to log); wall time in s."""
    t0 = time.perf_counter()
    with open(log, "a") as fh:
        rc = subprocess.call([*FLEXROBOT, *args], stdout=fh, stderr=subprocess.STDOUT, cwd=REPO)
    if rc != 0:
        sys.exit(f"optimize_bench: `flexrobot {' '.join(args)}` failed (exit {rc}), see {log}")
    return time.perf_counter() - t0


def step(cmd: str, study: Path, out: Path, extra: list[str], log: Path) -> float | None:
    """Run or resume one stage; None when its results are already there (cached)."""
    if (out / ("results.csv" if cmd == "study" else "trials.csv")).exists():
        return None
    resume = ["--resume"] if (out / "study.sqlite").exists() else []
    return run_cli([cmd, str(study), "-o", str(out), *extra, *resume], log)


def objectives(out: Path, csv_name: str) -> tuple[np.ndarray, int]:
    """(J_m, J_osc) of every simulated design of a finished (CSV) or running (SQLite) directory,
    and the number of simulations committed so far."""
    if (out / csv_name).exists():
        rows = [r for r in read_csv(out / csv_name) if r["status"] != "skipped"]
        ok = [r for r in rows if r["status"] == "ok"]
        return np.array([[float(r["J_m_percent"]), float(r["J_osc_m"])] for r in ok]).reshape(-1, 2), len(rows)
    con = sqlite3.connect(f"file:{out / 'study.sqlite'}?mode=ro", uri=True)
    try:
        m0 = float(con.execute("SELECT value FROM meta WHERE key = 'm0_kg'").fetchone()[0])
        ok = con.execute("SELECT mass_kg, J_osc_m FROM configs WHERE status = 'ok'").fetchall()
        n = con.execute("SELECT count(*) FROM configs WHERE status != 'skipped'").fetchone()[0]
    finally:
        con.close()
    return np.array([[(m / m0 - 1) * 100, j] for m, j in ok]).reshape(-1, 2), n


def grid_lifetimes_s(grid: Path, cache: Path) -> dict[int, float]:
    """Lifetimes (s) known of the grid's configurations: its fatigue stage's, and the cache's."""
    con = sqlite3.connect(f"file:{grid / 'study.sqlite'}?mode=ro", uri=True)
    try:
        known = {int(c): float(life) for c, life in con.execute(
            "SELECT c, lifetime_s FROM fatigue WHERE status = 'ok' AND lifetime_s IS NOT NULL")}
    finally:
        con.close()
    if cache.exists():
        known.update({int(c): float(v) for c, v in json.loads(cache.read_text()).items()})
    return known


def grid_feasible(grid: Path, study_file: Path, cache: Path) -> tuple[np.ndarray, int]:
    """(J_m, J_osc) of the grid designs known to meet the study's required life, enough of them
    that their front is the grid's feasible front (module doc: peeling), and the number of
    lifetimes estimated here (cached in `cache`)."""
    from flexrobot_sim.study.fatigue_stage import fatigue_task

    spec = load_study(study_file)
    need_s = spec.required_life_h * 3600.0
    con = sqlite3.connect(f"file:{grid / 'study.sqlite'}?mode=ro", uri=True)
    try:
        m0 = float(con.execute("SELECT value FROM meta WHERE key = 'm0_kg'").fetchone()[0])
        rows = con.execute("SELECT c, mass_kg, J_osc_m, mcap, points FROM configs WHERE status = 'ok'").fetchall()
    finally:
        con.close()
    life = grid_lifetimes_s(grid, cache)
    added: dict[int, float] = {}
    c_of = np.array([r[0] for r in rows])
    F = np.array([[(r[1] / m0 - 1) * 100, r[2]] for r in rows]).reshape(-1, 2)
    by_c = {r[0]: r for r in rows}
    while True:
        alive = np.array([life.get(int(c), math.inf) >= need_s for c in c_of])   # unknown: not yet ruled out
        front = np.flatnonzero(alive)[pareto_mask(F[alive])]
        unknown = [int(c_of[i]) for i in front if int(c_of[i]) not in life]
        if not unknown:
            break
        for c in unknown:
            _, _, _, mcap, points = by_c[c]
            r = fatigue_task(dict(c=c, out_dir=str(grid), mcap=mcap, point_materials=json.loads(points or "{}"),
                                  angles_deg=list(spec.angles_deg), haigh=spec.haigh, miner=spec.miner))
            if r["status"] != "ok":
                sys.exit(f"optimize_bench: the lifetime of grid configuration {c} failed: {r['status']}")
            life[c] = added[c] = float(r["lifetime_s"])
        if added:
            old = json.loads(cache.read_text()) if cache.exists() else {}
            cache.write_text(json.dumps({**old, **{str(k): v for k, v in added.items()}}, sort_keys=True))
    feasible = np.array([life.get(int(c), math.inf) >= need_s and int(c) in life for c in c_of])
    return F[feasible], len(added)


def search_feasible(out: Path) -> np.ndarray:
    """(J_m, J_osc) of the search's trials that meet the required life (trials.csv feasible)."""
    rows = [r for r in read_csv(out / "trials.csv") if r["status"] == "ok" and str(r["feasible"]) == "1"]
    return np.array([[float(r["J_m_percent"]), float(r["J_osc_m"])] for r in rows]).reshape(-1, 2)


def _walls(out: Path) -> dict:
    path = out / "walls.json"
    return json.loads(path.read_text()) if path.exists() else {}


def _search(name: str, study: Path, search_dir: Path, out: Path, args, log: Path) -> None:
    """Run (or resume) one search; its wall time to DIR/walls.json (printed when cached)."""
    wall = step("optimize", study, search_dir,
                ["--trials", str(args.trials), "--workers", str(args.workers), "--seed", str(args.seed),
                 "--compare", str(out / "grid")], log)
    walls = _walls(out)
    if wall is not None:
        walls[search_dir.name] = round(wall, 1)
        (out / "walls.json").write_text(json.dumps(walls, indent=1, sort_keys=True))
    known = walls.get(search_dir.name)
    print(f"{name}: {f'{wall:.0f} s wall' if wall is not None else 'cached'}"
          + (f" ({known:.0f} s wall when run)" if wall is None and known is not None else ""), flush=True)


def _verdict(ratio: float, n: int) -> str:
    return "met" if ratio >= TARGET_HV and n <= 200 else "MISSED"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default=str(REPO / "benchmarks" / "out" / "optimize"), metavar="DIR")
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--population", type=int, default=None,
                    help="NSGA-II population / TPE random start-up trials (default: the study's, 20)")
    ap.add_argument("--sampler", choices=SAMPLERS, default=DEFAULT_SAMPLER,
                    help=f"the search's optuna sampler (default: {DEFAULT_SAMPLER}, flexrobot optimize's default)")
    ap.add_argument("--steps", action="store_true", help="stepped sizes: 0.5 mm walls, 1 mm edges")
    ap.add_argument("--grid-only", action="store_true", help="only run (or resume) the reference grid")
    ap.add_argument("--partial", action="store_true",
                    help="run nothing: compare what the grid and the searches have committed so far")
    args = ap.parse_args(argv)
    bad = [m for wrong, m in ((args.population is not None and args.population < 2,
                               f"--population = {args.population} must be at least 2"),
                              (args.trials < 1, f"--trials = {args.trials} must be at least 1")) if wrong]
    if bad:
        print(f"optimize_bench: {bad[0]}", file=sys.stderr)        # bad input: one line, exit 2
        return 2
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    variant = variant_name(args.seed, args.population, args.steps, args.sampler)
    nolife = variant_name(args.seed, args.population, args.steps, args.sampler, life=False)
    study = write_study(out)
    search_study = write_study(out, variant, args.population, args.steps, args.sampler) if variant else study
    nolife_study = write_study(out, nolife, args.population, args.steps, args.sampler, life=False)
    search_dir = out / (f"optimize_{variant}" if variant else "optimize")
    nolife_dir = out / f"optimize_{nolife}"
    log = out / "bench.log"
    if not args.partial:
        wall_grid = step("study", study, out / "grid", ["--workers", str(args.workers)], log)
        print(f"grid: {'cached' if wall_grid is None else f'{wall_grid:.0f} s wall'}", flush=True)
        if args.grid_only:
            return 0
        _search(f"search with the life constraint ({search_dir.name})", search_study, search_dir, out, args, log)
        _search(f"search without the life requirement ({nolife_dir.name})", nolife_study, nolife_dir, out, args,
                log)
    life_h = load_study(study).required_life_h
    G, n_grid = objectives(out / "grid", "results.csv")
    print(f"grid: {n_grid} of {len(T_MM) ** 2 * len(A_MM) ** 2} simulations ({len(G)} ok)")
    label = f" ({args.sampler}, seed {args.seed}" + (f", population {args.population}" if args.population else "") \
        + (", steps" if args.steps else "") + ")"
    pairs = []          # (name, ratio, trials) of the like-for-like pairs measured
    O = U = OF = GF = None
    if (search_dir / "trials.csv").exists() or (search_dir / "study.sqlite").exists():
        O, n_opt = objectives(search_dir, "trials.csv")
        cmp = compare_fronts(O, G)
        print(f"search with the life constraint{label}: {n_opt} trials ({len(O)} ok)")
        print(f"  all its designs against all the grid's (not like for like: the grid's front holds designs that "
              f"break): hypervolume {cmp['hv_search']:.5f} / {cmp['hv_grid']:.5f} = {cmp['ratio'] * 100:.2f} %; "
              f"designs no grid point dominates: {len(cmp['undominated'])}")
        if (out / "grid" / "results.csv").exists() and (search_dir / "trials.csv").exists():
            GF, n_new = grid_feasible(out / "grid", study, out / "grid_lifetimes.json")
            OF = search_feasible(search_dir)
            fc = compare_fronts(OF, GF)
            pairs.append(("(a)", fc["ratio"], n_opt, len(fc["undominated"])))
            print(f"  (a) its designs meeting the required life ({life_h:g} h) against the grid's ({len(GF)} known "
                  f"feasible, {n_new} lifetimes estimated now), normalised on these fronts: {len(OF)} feasible, "
                  f"hypervolume {fc['hv_search']:.5f} / {fc['hv_grid']:.5f} = {fc['ratio'] * 100:.2f} % "
                  f"(target >= {TARGET_HV * 100:.0f} % in <= 200 trials: {_verdict(fc['ratio'], n_opt)}); "
                  f"designs no feasible grid design dominates: {len(fc['undominated'])}")
    if (nolife_dir / "trials.csv").exists() or (nolife_dir / "study.sqlite").exists():
        U, n_nl = objectives(nolife_dir, "trials.csv")
        nc = compare_fronts(U, G)
        pairs.append(("(b)", nc["ratio"], n_nl, len(nc["undominated"])))
        print(f"search without the life requirement{label}: {n_nl} trials ({len(U)} ok)")
        print(f"  (b) all its designs against all the grid's: hypervolume {nc['hv_search']:.5f} / "
              f"{nc['hv_grid']:.5f} = {nc['ratio'] * 100:.2f} % (target >= {TARGET_HV * 100:.0f} % in <= 200 "
              f"trials: {_verdict(nc['ratio'], n_nl)}); designs no grid point dominates: {len(nc['undominated'])}")
    if len(pairs) == 2:
        hv_ok = all(_verdict(r, n) == "met" for _, r, n, _ in pairs)
        free_ok = all(k >= 1 for *_, k in pairs)
        print(f"targets on the like-for-like pairs (a) and (b): >= {TARGET_HV * 100:.0f} % of the grid's "
              f"hypervolume in <= 200 trials: {'met' if hv_ok else 'MISSED'}; >= 1 design no grid design "
              f"dominates: {'met' if free_ok else 'MISSED'}")
    figure = out / (f"fronts_{variant}.png" if variant else "fronts.png")
    _figure([(G, "#4c72b0", "grid 6^4, all designs"), (GF, "#8fb3e0", "grid, meeting the life"),
             (OF, "#e8543f", "search, life constraint: meeting the life"),
             (U, "#2ca02c", "search without the life requirement")], figure)
    print(f"figure: {figure}")
    return 0


def _figure(series, path: Path) -> None:
    """Each (F, colour, label) of `series` that is not None: its designs and its front."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # why: plotting only at the end
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for F, colour, label in series:
        if F is None or not len(F):
            continue
        front = F[pareto_mask(F)]
        front = front[np.argsort(front[:, 0])]
        ax.scatter(F[:, 0], F[:, 1] * 1e3, s=5, color=colour, alpha=0.25)
        ax.step(front[:, 0], front[:, 1] * 1e3, where="post", color=colour, label=f"{label}: front")
        ax.scatter(front[:, 0], front[:, 1] * 1e3, s=14, color=colour)
    ax.set_xlabel("J_m [%]")
    ax.set_ylabel("J_osc [mm]")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


if __name__ == "__main__":
    sys.exit(main())
