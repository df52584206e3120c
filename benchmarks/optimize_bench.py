"""Optimiser vs grid benchmark (issue 14): the default robot with four parameters, wall
thicknesses t1, t2 in [1, 6] mm and tube edges a1, a2 in [25, 45] mm.

    nice -n 19 .venv/bin/python benchmarks/optimize_bench.py [-o DIR] [--trials 200] [--workers 2]
        [--grid-only] [--partial]

Reference: the full 6^4 grid (t in 1, 2, ..., 6 mm; a in 25, 29, ..., 45 mm: 1296 simulations)
through `flexrobot study`, cached in DIR/grid (rerunning the script resumes it, a finished grid
is reused). Then `flexrobot optimize` with the same study file and at most --trials
simulations into DIR/optimize (resumed too). Both fronts are compared on the hypervolume of the
(J_m, J_osc) Pareto set of every successfully simulated design, with the objectives normalised
by the ideal and nadir points of the union of both fronts and the reference point 1.1 in each
(flexrobot_sim.optimize.hypervolume). Targets: >= 98 % of the grid's hypervolume within the
trials, and at least one optimiser design that no grid point dominates. Prints both
hypervolumes, the trial counts and the wall times; DIR/fronts.png shows both fronts.
"""

import argparse
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from flexrobot_sim.optimize.hypervolume import compare_fronts
from flexrobot_sim.study.pareto import pareto_mask
from flexrobot_sim.study.results import read_csv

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
      - {{key: links.1.section.t, label: t1, unit: mm, low: 0.001, high: 0.006}}
      - {{key: links.2.section.t, label: t2, unit: mm, low: 0.001, high: 0.006}}
      - {{key: links.1.section.a, label: a1, unit: mm, low: 0.025, high: 0.045}}
      - {{key: links.2.section.a, label: a2, unit: mm, low: 0.025, high: 0.045}}
"""


def write_study(out: Path) -> Path:
    path = out / "bench.yaml"
    text = STUDY_YAML.format(t=[v / 1000 for v in T_MM], a=[v / 1000 for v in A_MM])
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default=str(REPO / "benchmarks" / "out" / "optimize"), metavar="DIR")
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--grid-only", action="store_true", help="only run (or resume) the reference grid")
    ap.add_argument("--partial", action="store_true",
                    help="run nothing: compare what the grid and the search have committed so far")
    args = ap.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    study = write_study(out)
    log = out / "bench.log"
    if not args.partial:
        wall_grid = step("study", study, out / "grid", ["--workers", str(args.workers)], log)
        print(f"grid: {'cached' if wall_grid is None else f'{wall_grid:.0f} s wall'}", flush=True)
        if args.grid_only:
            return 0
        wall_opt = step("optimize", study, out / "optimize",
                        ["--trials", str(args.trials), "--workers", str(args.workers), "--seed", str(args.seed),
                         "--compare", str(out / "grid")], log)
        print(f"optimize: {'cached' if wall_opt is None else f'{wall_opt:.0f} s wall'}", flush=True)
    G, n_grid = objectives(out / "grid", "results.csv")
    O, n_opt = objectives(out / "optimize", "trials.csv")
    cmp = compare_fronts(O, G)
    ratio = cmp["ratio"]
    print(f"grid:      {n_grid} of {len(T_MM) ** 2 * len(A_MM) ** 2} simulations ({len(G)} ok), "
          f"hypervolume {cmp['hv_grid']:.5f}")
    print(f"optimizer: {n_opt} trials ({len(O)} ok), hypervolume {cmp['hv_search']:.5f} = {ratio * 100:.2f} % of "
          f"the grid's (target >= {TARGET_HV * 100:.0f} % in <= 200 trials: "
          f"{'met' if ratio >= TARGET_HV and n_opt <= 200 else 'MISSED'})")
    print(f"optimizer designs no grid point dominates: {len(cmp['undominated'])} (target >= 1: "
          f"{'met' if len(cmp['undominated']) else 'MISSED'})")
    _figure(G, O, out / "fronts.png")
    print(f"figure: {out / 'fronts.png'}")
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
