"""Fatigue benchmark: flexrobot_fatigue side by side with named peers, in one process.

1. Rainflow counting of a 1e6-sample random walk: flexrobot vs `rainflow` 3.2.0 (target >= 20x)
   and vs fatpack's counting on the same exact, unbinned reversals (target: faster); the cycles
   must be identical (rainflow: same values in the same order; fatpack: same closed cycles, and its
   residue equals our half cycles).
2. Full critical-plane analysis (Algorithm 2) of 180 planes x 1e5 samples (target <= 0.1 s) vs
   looping `rainflow` over the planes with the same damage evaluation; damages must agree.
3. The streaming accumulator over 1e8 samples in chunks: memory (tracemalloc of the Python heap,
   the accumulator's arrays, process peak RSS) at 1e6, 1e7 and 1e8 samples must stay flat.

Run: .venv/bin/python benchmarks/fatigue_bench.py [--quick]   (--quick: smaller sizes, ~1 min)
"""

import argparse
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import fatpack
import numpy as np
import rainflow

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flexrobot_fatigue.accumulator import (
    DamageAccumulator,  # noqa: E402
    analyse_point,  # noqa: E402
)
from flexrobot_fatigue.cutting_plane import default_angles_deg, shear_on_planes  # noqa: E402
from flexrobot_fatigue.material import get_material  # noqa: E402
from flexrobot_fatigue.miner import miner_damage  # noqa: E402
from flexrobot_fatigue.rainflow import count_reversals, extract_cycles, reversals  # noqa: E402

ROWS: list[tuple] = []


def best(fn, repeat):
    """(best wall time in s, last result) of repeat calls."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def row(case, ours_s, peer, peer_s, target, ok):
    ROWS.append((case, ours_s, peer, peer_s, target, ok))
    print(f"  {case}: flexrobot {ours_s * 1e3:.2f} ms, {peer} {peer_s * 1e3:.1f} ms "
          f"-> {peer_s / ours_s:.1f}x ({target}: {'met' if ok else 'MISSED'})", flush=True)


def bench_rainflow(n):
    print(f"[1] rainflow counting, {n:.0e}-sample random walk", flush=True)
    x = np.cumsum(np.random.default_rng(0).standard_normal(n))
    extract_cycles(x[:100])                                             # compile / load the cache
    ours_s, c = best(lambda: extract_cycles(x), 7)
    t0 = time.perf_counter()
    ref = np.array([cyc[:3] for cyc in rainflow.extract_cycles(x)])
    ref_s = time.perf_counter() - t0
    same = (np.array_equal(c.range, ref[:, 0]) and np.array_equal(c.mean, ref[:, 1])
            and np.array_equal(c.count, ref[:, 2]))
    assert same, "cycles differ from rainflow 3.2.0"
    row(f"rainflow {n:.0e} samples, {len(c)} cycles", ours_s, "rainflow 3.2.0", ref_s, ">= 20x",
        ref_s / ours_s >= 20)

    _, rev = reversals(x)
    count_reversals(rev[:100])
    ours_rev_s, cr = best(lambda: count_reversals(rev), 7)
    fp_s, (fp_cycles, fp_residue) = best(lambda: fatpack.find_rainflow_cycles(rev), 2)
    full = cr.count == 1.0
    pairs = np.sort(np.ascontiguousarray(np.c_[cr.start[full], cr.end[full]]).view("f8,f8").ravel())
    fp_pairs = np.sort(np.ascontiguousarray(fp_cycles).view("f8,f8").ravel())
    half = ~full
    same = np.array_equal(pairs, fp_pairs) and np.array_equal(np.r_[cr.start[half], cr.end[half][-1:]], fp_residue)
    assert same, "cycles differ from fatpack"
    row(f"counting {rev.size} exact reversals", ours_rev_s, "fatpack 4-point", fp_s, "faster", fp_s > ours_rev_s)


def _planes_with_rainflow(t, sigma, tau, material, angles):
    damage = []
    for row_ in shear_on_planes(sigma, tau, angles):
        c = np.array([cyc[:3] for cyc in rainflow.extract_cycles(row_)])
        damage.append(miner_damage(2 * c[:, 1], c[:, 0], c[:, 2], material))   # Tresca: 2 tau_m, 2 tau_a
    return np.array(damage)


def bench_critical_plane(n, peer_planes):
    angles = default_angles_deg()
    print(f"[2] critical-plane analysis, {angles.size} planes x {n:.0e} samples", flush=True)
    mat = get_material("S355")
    rng = np.random.default_rng(1)
    t = np.arange(n) * 1e-3
    signals = {
        "random walk": (np.cumsum(rng.standard_normal(n)) * 3e6, np.cumsum(rng.standard_normal(n)) * 2e6),
        "smooth vibration": (150e6 * np.sin(2 * np.pi * 0.5 * t) + 40e6 * np.sin(2 * np.pi * 23 * t),
                             30e6 * np.cos(2 * np.pi * 0.5 * t) + 10e6 * np.sin(2 * np.pi * 31 * t)),
    }
    for label, (sigma, tau) in signals.items():
        analyse_point(t[:1000], sigma[:1000], tau[:1000], mat)
        ours_s, r = best(lambda s=sigma, u=tau: analyse_point(t, s, u, mat), 7)
        sub = angles[:: max(1, angles.size // peer_planes)]
        t0 = time.perf_counter()
        ref = _planes_with_rainflow(t, sigma, tau, mat, sub)
        peer_s = (time.perf_counter() - t0) * angles.size / sub.size        # scaled to all planes
        ours_sub = r.damage_per_plane[:: max(1, angles.size // peer_planes)]
        np.testing.assert_allclose(ours_sub, ref, rtol=1e-9, atol=0)
        peer = "rainflow loop" + ("" if sub.size == angles.size else f" ({sub.size} planes, scaled)")
        row(f"{label}: D_max {r.damage:.3g} at {r.critical_angle_deg:g} deg", ours_s, peer, peer_s,
            "<= 100 ms", ours_s <= 0.1)


def _rss_now_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def bench_streaming(total, chunk):
    angles = default_angles_deg()
    print(f"[3] streaming accumulator, {total:.0e} samples in chunks of {chunk:.0e}, {angles.size} planes",
          flush=True)
    mat = get_material("S355")
    acc = DamageAccumulator(mat, angles_deg=angles, name="bench")
    rng = np.random.default_rng(2)
    w = 2 * np.pi * np.array([0.37, 7.1, 23.3])                          # incommensurate: never periodic
    k = np.arange(chunk)
    dt = 1e-3
    marks = [m for m in (10**6, 10**7, 10**8) if m <= total]
    tracemalloc.start()
    t0 = time.perf_counter()
    done = 0
    print(f"  {'samples':>9} {'elapsed':>9} {'MS/s':>6} {'heap now':>9} {'heap peak':>9} {'state':>8} "
          f"{'residue':>7} {'RSS now':>8} {'RSS peak':>8}  D_max", flush=True)
    while done < total:
        t = (done + k) * dt
        amp = 1.0 + 0.3 * rng.standard_normal()                          # the load level varies per chunk
        sigma = amp * (120e6 * np.sin(w[0] * t) + 60e6 * np.sin(w[1] * t) + 25e6 * np.sin(w[2] * t))
        tau = amp * (50e6 * np.cos(w[0] * t) + 30e6 * np.sin(w[2] * t + 0.3))
        acc.feed(t, sigma, tau)
        done += chunk
        if marks and done >= marks[0]:
            marks.pop(0)
            cur, peak = tracemalloc.get_traced_memory()
            el = time.perf_counter() - t0
            r = acc.result()
            print(f"  {done:9.0e} {el:8.1f}s {done / el / 1e6:6.1f} {cur / 2**20:8.2f}M {peak / 2**20:8.2f}M "
                  f"{acc.memory_bytes / 2**20:7.2f}M {acc.residue_length:7d} {_rss_now_mb():7.0f}M "
                  f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:7.0f}M  {r.damage:.4g}", flush=True)
    tracemalloc.stop()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes (about a minute)")
    args = ap.parse_args(argv)
    if args.quick:
        bench_rainflow(200_000)
        bench_critical_plane(100_000, peer_planes=18)
        bench_streaming(10**7, 100_000)
    else:
        bench_rainflow(1_000_000)
        bench_critical_plane(100_000, peer_planes=180)
        bench_streaming(10**8, 1_000_000)
    print("\n| case | flexrobot [ms] | peer | peer [ms] | ratio | target |")
    print("|---|---:|---|---:|---:|---|")
    for case, ours_s, peer, peer_s, target, ok in ROWS:
        print(f"| {case} | {ours_s * 1e3:.2f} | {peer} | {peer_s * 1e3:.1f} | {peer_s / ours_s:.1f}x | "
              f"{target} {'met' if ok else 'MISSED'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
