"""Optimiser vs grid benchmark (issue 14): the default robot with four parameters, wall
thicknesses t1, t2 in [1, 6] mm and tube edges a1, a2 in [25, 45] mm.

    nice -n 19 .venv/bin/python benchmarks/optimize_bench.py [-o DIR] [--trials 200] [--workers 2]
        [--seed 1] [--population N] [--sampler nsga2|tpe] [--steps] [--grid-only] [--partial]

Reference: the full 6^4 grid (t in 1, 2, ..., 6 mm; a in 25, 29, ..., 45 mm: 1296 simulations)
through `flexrobot study`, cached in DIR/grid (rerunning the script resumes it, a finished grid
is reused). Then `flexrobot optimize` with the same study file and at most --trials
simulations into DIR/optimize (resumed too). Both fronts are compared on the hypervolume of the
(J_m, J_osc) Pareto set of every successfully simulated design, with the objectives normalised
by the ideal and nadir points of the union of both fronts and the reference point 1.1 in each
(flexrobot_sim.optimize.hypervolume). Targets: >= 98 % of the grid's hypervolume within the
trials, and at least one optimiser design that no grid point dominates.

The search treats the required life as a constraint (the study file's required_life_h), the
grid's front above does not: its lightest designs break (lifetime 0 to a few hundred h). So the
script also compares the designs that meet the required life: every trial's lifetime is in
trials.csv; of the grid, `flexrobot study` estimated the lifetime of its Pareto candidates only,
so the grid's feasible front is found by peeling: the front of the grid designs not known to
fail, the lifetime of each member without one estimated (the study's own fatigue_task on its
saved run, cached in DIR/grid_lifetimes.json), the failing ones dropped, until every member of
the front meets the required life. Prints both
hypervolumes, the trial counts and the wall times; DIR/fronts.png shows both fronts.

Variants of the search (each in its own DIR/optimize_<variant> with its own study file
DIR/bench_<variant>.yaml, the grid shared): --seed S (other than 1), --population N (NSGA-II's
population; the study default is 20), --steps (manufacturable sizes: walls in 0.5 mm, edges in
1 mm steps, the range ends included). The default search is DIR/optimize.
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


def variant_name(seed: int, population: int | None, steps: bool, sampler: str = "nsga2") -> str:
    """'' for the default search, else e.g. 'pop10', 'seed2_steps', 'tpe'."""
    parts = ([f"seed{seed}"] if seed != 1 else []) + ([f"pop{population}"] if population else []) + \
        (["steps"] if steps else []) + ([sampler] if sampler != "nsga2" else [])
    return "_".join(parts)


def write_study(out: Path, variant: str = "", population: int | None = None, steps: bool = False,
                sampler: str = "nsga2") -> Path:
    path = out / (f"bench_{variant}.yaml" if variant else "bench.yaml")
    text = STUDY_YAML.format(t=[v / 1000 for v in T_MM], a=[v / 1000 for v in A_MM],
                             t_step=f", step: {STEP_T_M}" if steps else "",
                             a_step=f", step: {STEP_A_M}" if steps else "",
                             population=(f"    population: {population}\n" if population else "")
                             + (f"    sampler: {sampler}\n" if sampler != "nsga2" else ""))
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default=str(REPO / "benchmarks" / "out" / "optimize"), metavar="DIR")
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--population", type=int, default=None, help="NSGA-II population (default: the study's, 20)")
    ap.add_argument("--sampler", choices=("nsga2", "tpe"), default="nsga2", help="the search's optuna sampler")
    ap.add_argument("--steps", action="store_true", help="stepped sizes: 0.5 mm walls, 1 mm edges")
    ap.add_argument("--grid-only", action="store_true", help="only run (or resume) the reference grid")
    ap.add_argument("--partial", action="store_true",
                    help="run nothing: compare what the grid and the search have committed so far")
    args = ap.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    if args.population is not None and args.population < 2:
        sys.exit(f"optimize_bench: --population = {args.population} must be at least 2")
    variant = variant_name(args.seed, args.population, args.steps, args.sampler)
    study = write_study(out)
    search_study = write_study(out, variant, args.population, args.steps, args.sampler) if variant else study
    search_dir = out / (f"optimize_{variant}" if variant else "optimize")
    log = out / "bench.log"
    if not args.partial:
        wall_grid = step("study", study, out / "grid", ["--workers", str(args.workers)], log)
        print(f"grid: {'cached' if wall_grid is None else f'{wall_grid:.0f} s wall'}", flush=True)
        if args.grid_only:
            return 0
        wall_opt = step("optimize", search_study, search_dir,
                        ["--trials", str(args.trials), "--workers", str(args.workers), "--seed", str(args.seed),
                         "--compare", str(out / "grid")], log)
        print(f"optimize: {'cached' if wall_opt is None else f'{wall_opt:.0f} s wall'}", flush=True)
    G, n_grid = objectives(out / "grid", "results.csv")
    O, n_opt = objectives(search_dir, "trials.csv")
    cmp = compare_fronts(O, G)
    ratio = cmp["ratio"]
    print(f"grid:      {n_grid} of {len(T_MM) ** 2 * len(A_MM) ** 2} simulations ({len(G)} ok), "
          f"hypervolume {cmp['hv_grid']:.5f}")
    print(f"optimizer{f' ({variant})' if variant else ''}: {n_opt} trials ({len(O)} ok), hypervolume {cmp['hv_search']:.5f} = {ratio * 100:.2f} % of "
          f"the grid's (target >= {TARGET_HV * 100:.0f} % in <= 200 trials: "
          f"{'met' if ratio >= TARGET_HV and n_opt <= 200 else 'MISSED'})")
    print(f"optimizer designs no grid point dominates: {len(cmp['undominated'])} (target >= 1: "
          f"{'met' if len(cmp['undominated']) else 'MISSED'})")
    if (out / "grid" / "results.csv").exists() and (search_dir / "trials.csv").exists():
        GF, n_new = grid_feasible(out / "grid", study, out / "grid_lifetimes.json")
        OF = search_feasible(search_dir)
        fc = compare_fronts(OF, GF)
        print(f"designs meeting the required life ({load_study(study).required_life_h:g} h), normalised on "
              f"their fronts: grid {len(GF)} known feasible ({n_new} lifetimes estimated now), hypervolume "
              f"{fc['hv_grid']:.5f}; optimizer {len(OF)} feasible, hypervolume {fc['hv_search']:.5f} = "
              f"{fc['ratio'] * 100:.2f} % of the grid's ({'met' if fc['ratio'] >= TARGET_HV else 'MISSED'}); "
              f"feasible optimizer designs no feasible grid design dominates: {len(fc['undominated'])}")
    figure = out / (f"fronts_{variant}.png" if variant else "fronts.png")
    _figure(G, O, figure)
    print(f"figure: {figure}")
    return 0


def _figure(G: np.ndarray, O: np.ndarray, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # why: plotting only at the end
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for F, colour, label in ((G, "#4c72b0", "grid 6^4"), (O, "#e8543f", "optimize")):
        front = F[pareto_mask(F)]
        front = front[np.argsort(front[:, 0])]
        ax.scatter(F[:, 0], F[:, 1] * 1e3, s=5, color=colour, alpha=0.25)
        ax.step(front[:, 0], front[:, 1] * 1e3, where="post", color=colour, label=f"{label} front")
        ax.scatter(front[:, 0], front[:, 1] * 1e3, s=14, color=colour)
    ax.set_xlabel("J_m [%]")
    ax.set_ylabel("J_osc [mm]")
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=130)


if __name__ == "__main__":
    sys.exit(main())
