"""Design study benchmark: the default study (config/study.yaml, 36 configurations, simulations
and the candidates' fatigue included) end to end, on 1 and 2 local workers, optionally on a
2-worker Dask LocalCluster, side by side in one run.

    .venv/bin/python benchmarks/study_bench.py [--dask] [--workers 1,2]

Prints the wall time of each run, the 1 -> 2 worker speed-up, the split between the simulation
and fatigue stages (summed worker time) and whether the 2-worker run meets the 60 s target.
Every run must give byte-identical results.csv, which the script checks.
"""

import argparse
import os
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

from flexrobot_sim.study.runner import Progress, run_study
from flexrobot_sim.study.spec import load_study

TARGET_S = 60.0


def stage_times(out: Path) -> tuple[float, float, int]:
    con = sqlite3.connect(out / "study.sqlite")
    sim = con.execute("SELECT coalesce(sum(wall_s), 0), count(*) FROM configs WHERE status = 'ok'").fetchone()
    fat = con.execute("SELECT coalesce(sum(wall_s), 0) FROM fatigue").fetchone()[0]
    con.close()
    return float(sim[0]), float(fat), int(sim[1])


def one(label: str, spec, root: Path, **kw) -> dict:
    out = root / label.replace(" ", "_")
    t0 = time.perf_counter()
    run = run_study(spec, out, progress=Progress(enabled=False, stream=open(os.devnull, "w")), **kw)
    wall = time.perf_counter() - t0
    sim_s, fat_s, n_ok = stage_times(out)
    print(f"{label:>26}: {wall:7.2f} s wall   (simulate {sim_s:6.1f} s + fatigue {fat_s:5.1f} s of worker "
          f"time, {n_ok} configurations ok, chosen c={run.result.chosen.c if run.result.chosen else None})",
          flush=True)
    return dict(wall=wall, csv=(out / "results.csv").read_text(), sim=sim_s, fat=fat_s)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default="1,2", help="comma-separated local worker counts (default 1,2)")
    ap.add_argument("--dask", action="store_true", help="also run on a 2-worker Dask LocalCluster")
    ap.add_argument("--study", default=None, help="study file (default: config/study.yaml)")
    args = ap.parse_args(argv)
    spec = load_study(args.study)
    counts = [int(w) for w in args.workers.split(",")]
    print(f"study {spec.name!r}: {spec.size} configurations, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f} before the runs (other processes on the cores distort the speed-up)",
          flush=True)
    results = {}
    with tempfile.TemporaryDirectory(prefix="study_bench_") as tmp:
        root = Path(tmp)
        for w in counts:
            results[f"local pool, {w} worker(s)"] = one(f"local pool {w} worker(s)", spec, root, workers=w)
        if args.dask:
            from distributed import LocalCluster

            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
                results["dask LocalCluster, 2"] = one("dask LocalCluster 2 procs", spec, root,
                                                      scheduler=cl.scheduler_address)
    runs = list(results.values())
    same = all(r["csv"] == runs[0]["csv"] for r in runs)
    print(f"results.csv identical across runs: {same}")
    if 1 in counts and 2 in counts:
        w1, w2 = results["local pool, 1 worker(s)"]["wall"], results["local pool, 2 worker(s)"]["wall"]
        print(f"speed-up 1 -> 2 workers: {w1 / w2:.2f}x")
    if 2 in counts:
        w2 = results["local pool, 2 worker(s)"]["wall"]
        print(f"2-worker wall time {w2:.1f} s vs target {TARGET_S:.0f} s: "
              f"{'met' if w2 <= TARGET_S else 'MISSED'} ({w2 / TARGET_S:.2f} of the target)")
    if args.dask and 2 in counts:
        print(f"dask LocalCluster / local pool (2 workers): "
              f"{results['dask LocalCluster, 2']['wall'] / results['local pool, 2 worker(s)']['wall']:.2f}x")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
