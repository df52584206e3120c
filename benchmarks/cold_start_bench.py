"""Cold start on a fresh clone (issue 17): `make setup` (fresh venv, empty numba cache), then the
first `flexrobot simulate` of the default robot and of a one-link robot with a prescribed joint,
and the first `make demo`; wall times, the time to each command's first output line, and the
ratios against the issue's targets.

The clone is `git clone` of this work tree plus its uncommitted and untracked files (git ls-files
-co --exclude-standard), so it measures the tree as it is.  The venv is new and so are the
package caches, as on a fresh machine (uv's cache in a new temporary directory, pip's off);
numba's cache starts empty (`__pycache__` of the clone, NUMBA_CACHE_DIR unset).  Takes a few
minutes; run it on a quiet machine.

Usage: python benchmarks/cold_start_bench.py [--keep] [--no-demo]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

# The targets (seconds), on this 2-core machine, quiet.
TARGET_COMPILE_S = 30.0
TARGET_FIRST_SIMULATE_S = 10.0
TARGET_DEMO_FROM_CLONE_S = 120.0
TARGET_FIRST_OUTPUT_S = 2.0


def fresh_clone(dest: Path) -> Path:
    """git clone of REPO into dest, then its uncommitted and untracked files copied over."""
    subprocess.run(["git", "clone", "-q", str(REPO), str(dest)], check=True)
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=REPO, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for f in filter(None, files):
        src = REPO / f
        if src.is_file():
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / f)
        elif not src.exists() and (dest / f).exists():       # deleted in the work tree
            (dest / f).unlink()
    return dest


def timed(cmd: list[str], cwd: Path, env: dict, marker: str | None = None):
    """Run cmd (stdout and stderr merged), echoing it; returns (wall s, first-output s, s at the
    first line containing marker or None, exit code)."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         bufsize=1)
    first = t_marker = None
    for line in p.stdout:
        now = time.perf_counter() - t0
        if first is None:
            first = now
        if marker and t_marker is None and marker in line:
            t_marker = now
        print(f"  {now:7.1f} s | {line.rstrip()}", flush=True)
    code = p.wait()
    return time.perf_counter() - t0, first, t_marker, code


def ratio(value: float | None, target: float) -> str:
    if value is None:
        return "n/a"
    return f"{value:7.1f} s  (target {target:.0f} s: {value / target:.2f}x, {'met' if value <= target else 'MISSED'})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", action="store_true", help="keep the temporary clone")
    ap.add_argument("--no-demo", action="store_true", help="skip the first `make demo`")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="flexrobot-cold-"))
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "VIRTUAL_ENV", "PYTHONPATH")}
    env.update(UV_CACHE_DIR=str(tmp / "uv-cache"), PIP_NO_CACHE_DIR="1")      # no package cache either
    try:
        repo = fresh_clone(tmp / "flexrobot")
        print(f"== fresh clone in {repo}", flush=True)
        print("== make setup (fresh venv, empty numba cache)", flush=True)
        setup_s, setup_first, t_kernels, code = timed(["make", "setup"], repo, env, "compiling simulation kernels")
        if code:
            print(f"make setup failed ({code})")
            return 1
        pip_s = t_kernels if t_kernels is not None else setup_s
        compile_s = setup_s - pip_s
        fl = str(repo / ".venv" / "bin" / "flexrobot")
        print("== first flexrobot simulate (default robot)", flush=True)
        sim_s, sim_first, _, code = timed([fl, "simulate"], repo, env)
        one_link = tmp / "one_link.yaml"
        subprocess.run([str(repo / ".venv" / "bin" / "python"), "-c",
                        "import sys, yaml; from flexrobot_sim.example_robots import elastic_chain_spec as s; "
                        "d = s(1, shapes=(4, 2, 1)); d['joints'][0]['prescribed'] = True; "
                        "yaml.safe_dump(d, open(sys.argv[1], 'w'))", str(one_link)], check=True, cwd=repo, env=env)
        print("== first flexrobot simulate of another layout (1 link, prescribed joint, shapes 4,2,1)", flush=True)
        sim1_s, sim1_first, _, code1 = timed([fl, "simulate", "--robot", str(one_link)], repo, env)
        demo_s = demo_first = None
        if not args.no_demo:
            print("== first make demo", flush=True)
            demo_s, demo_first, _, dcode = timed(["make", "demo"], repo, env)
            if dcode:
                print(f"make demo failed ({dcode})")
        print("\n== cold start summary (fresh clone, fresh venv, empty numba cache)")
        print(f"  make setup:                     {setup_s:7.1f} s  (pip and install {pip_s:.1f} s, "
              f"kernel compile {compile_s:.1f} s); first output after {setup_first:.1f} s")
        print(f"  kernel compile in make setup:   {ratio(compile_s, TARGET_COMPILE_S)}")
        print(f"  first flexrobot simulate:       {ratio(sim_s, TARGET_FIRST_SIMULATE_S)}  exit {code}")
        print(f"    first output after            {ratio(sim_first, TARGET_FIRST_OUTPUT_S)}")
        print(f"  first simulate, 1-link layout:  {ratio(sim1_s, TARGET_FIRST_SIMULATE_S)}  exit {code1}")
        print(f"    first output after            {ratio(sim1_first, TARGET_FIRST_OUTPUT_S)}")
        if demo_s is not None:
            print(f"  first make demo:                {demo_s:7.1f} s; first output after {demo_first:.1f} s")
            print(f"  make demo from a fresh clone:   {ratio(setup_s + demo_s, TARGET_DEMO_FROM_CLONE_S)}"
                  "  (setup + demo)")
        return 0
    finally:
        if args.keep:
            print(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
