"""ROS graph throughput on real FastDDS, every node in its own process.

Prints, in one run:
  1. sim_node real-time factor (RTF = sim s / wall s, as fast as possible, no subscribers) against
     its peer, the bare library simulation (simulate.stream in-process, no ROS);
  2. end-to-end stress throughput sim_node -> recorder_node + fatigue_node with nothing lost
     (stress samples/s; one sample = sigma and tau of every critical point), checked by the
     recorder's loss report and the sample count the fatigue node analysed: --repeat runs at the
     default batch size (median, min, max), then one at batch_size 50;
  3. the same chain fed by player_node at rate 0 (the transport and the consumers without the
     simulation), for two batch sizes: stress samples/s, against the 20,000 samples/s target;
  4. encoding a stress batch: flexrobot's CDR encoder against rclpy typed messages + serialize;
  5. the arm markers (markers.py): building and encoding a display frame in-process, and the sim
     chain of 2. with markers at the default 30 Hz against marker_rate_hz 0 in --repeat interleaved
     pairs (ABBA order): the median of the per-pair ratios of the throughput and of the CPU seconds
     per simulated second of each process (sim_node, recorder, fatigue node; from the sim's start
     line to the process's exit, /proc and the child's rusage) (--only markers runs just this part).

Usage: .venv/bin/python benchmarks/ros_bench.py [--cycles N] [--tile N] [--timeout S] [--repeat N]
       [--only markers] [--marker-rate HZ]
"""

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import yaml

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from flexrobot_common import cdr, topics  # noqa: E402
from flexrobot_common.ros_node import stream_qos  # noqa: E402
from flexrobot_sim.nodes.sim_node import CHUNK_S  # noqa: E402
from flexrobot_sim.streams import DEFAULT_BATCH  # noqa: E402

MODULES = {
    "sim_node": "flexrobot_sim.nodes.sim_node",
    "recorder_node": "flexrobot_sim.nodes.recorder_node",
    "player_node": "flexrobot_sim.nodes.player_node",
    "fatigue_node": "flexrobot_fatigue.nodes.fatigue_node",
}


def env_for(domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RMW_IMPLEMENTATION="rmw_fastrtps_cpp", PYTHONUNBUFFERED="1")
    env.pop("ROS_STATIC_PEERS", None)
    return env


def start(name, params, env, work):
    pf = work / f"{name}.yaml"
    pf.write_text(yaml.safe_dump({name: {"ros__parameters": params}}))
    log = open(work / f"{name}.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", MODULES[name], "--ros-args", "--params-file", str(pf)],
                            env=env, stdout=log, stderr=subprocess.STDOUT, cwd=work)
    proc.log_path = work / f"{name}.log"
    return proc


def log_has(proc, pattern) -> bool:
    return re.search(pattern, proc.log_path.read_text()) is not None


def log_time(proc, pattern):
    """Wall time (s) of the first log line matching pattern (rcutils stamps lines with wall time)."""
    for line in proc.log_path.read_text().splitlines():
        if re.search(pattern, line):
            return float(re.search(r"\[(\d+\.\d+)\]", line).group(1))
    raise RuntimeError(f"{pattern!r} not in {proc.log_path}")


class Probe:
    """In-process node waiting for the fatigue node's result on all n samples."""

    timeout_s = 300.0

    def __init__(self, env):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from trajectory_msgs.msg import JointTrajectory

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node("bench_probe", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.done_at = None
        self.want_t = None
        self.seen = (0, None)                      # fatigue messages received, last t_task_s
        self.sub = self.node.create_subscription(JointTrajectory, topics.FATIGUE, self._on, stream_qos(), raw=True)

    def wait_matched(self, timeout_s=60.0):
        """Until the fatigue node's publisher is matched (its outputs are volatile: a result
        published before the match would never arrive here)."""
        deadline = time.monotonic() + timeout_s
        while self.sub.get_publisher_count() < 1:
            if time.monotonic() > deadline:
                raise RuntimeError("the fatigue node's output was not matched")
            self.ex.spin_once(timeout_sec=0.05)

    def _on(self, data):
        msg = cdr.decode_trajectory(data)
        t_task = [v for n, v in zip(msg.joint_names, msg.positions[0], strict=True) if n.endswith(".t_task_s")]
        self.seen = (self.seen[0] + 1, t_task[0] if t_task else None)
        # done when the result covers the last sample (its header stamp: the periodic estimate's
        # t_task_s is the cycle's length, not the sim time reached)
        if self.want_t is not None and self.done_at is None and msg.stamp_ns * 1e-9 >= self.want_t - 1e-9:
            self.done_at = time.time()

    def wait(self, procs, started, timeout=600.0):
        """Spin until the fatigue result covers the run; CPU s per process between started() and then."""
        deadline = time.monotonic() + timeout
        cpu0 = None
        while self.done_at is None and time.monotonic() < deadline:
            self.ex.spin_once(timeout_sec=0.01)
            if cpu0 is None and started():
                cpu0 = [cpu_s(p) for p in procs]
        used = [cpu_s(p) - c for p, c in zip(procs, cpu0, strict=True)] if cpu0 and self.done_at else None
        return self.done_at, used

    def close(self):
        import rclpy

        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def cpu_s(proc) -> float:
    """CPU seconds (user + system, all threads) the process has used so far (Linux /proc)."""
    fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def stop_all(procs):
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(60)
        except subprocess.TimeoutExpired:
            p.kill()


def loss_report(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        meta = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    report = json.loads(meta["flexrobot.recorder"]["loss_report"])
    return sum(r["lost_messages"] + r["missing_samples"] + r["dds_lost"] for r in report.values())


def bench_library_rtf(cycles):
    from flexrobot_sim.robot import load_robot
    from flexrobot_sim.simulate import stream

    robot = load_robot()
    list(stream(robot, chunk_s=CHUNK_S, cycles=1))         # compile / warm caches
    t0 = time.perf_counter()
    n = sum(c.t_s.size for c in stream(robot, chunk_s=CHUNK_S, cycles=cycles))   # the node's chunks
    wall = time.perf_counter() - t0
    return (n - 1) / 1000.0 / wall


def bench_sim_node_rtf(cycles, env, work):
    sim = start("sim_node", {"real_time_factor": 0.0, "cycles": cycles}, env, work)
    sim.wait(600)
    m = re.search(r"real-time factor ([\d.]+)\)", sim.log_path.read_text())
    return float(m.group(1))


def bench_chain(source, env, work, *, n_samples, t_last_s, extra):
    """source -> recorder + fatigue; returns (samples/s, lost)."""
    probe = Probe(env)
    probe.want_t = t_last_s
    out = work / "chain.mcap"
    rec = start("recorder_node", {"output": str(out)}, env, work)
    fat = start("fatigue_node", {"miner": "elementary", "publish_rate_hz": 10.0}, env, work)
    probe.wait_matched()
    wait = [f"{topics.STRESS}=2", f"{topics.TASK_CYCLE}=2"] + [
        f"{t}=1" for t in topics.SIM_TOPICS if t not in (topics.STRESS, topics.TASK_CYCLE)]
    if source == "sim_node":
        src = start("sim_node", {"real_time_factor": 0.0, "wait_for_subscribers": wait, **extra}, env, work)
        start_pattern = "simulating"
    else:
        src = start("player_node", {"rate": 0.0, "wait_for_subscribers": wait, **extra}, env, work)
        start_pattern = "playing"
    try:
        done, used = probe.wait([src, rec, fat], lambda: log_has(src, start_pattern), Probe.timeout_s)
        src.wait(600)
        t0 = log_time(src, start_pattern)
        if done is None:
            raise RuntimeError(f"no complete fatigue result (received {probe.seen[0]} fatigue messages, the last "
                               f"at t_task = {probe.seen[1]} s, waiting for {t_last_s} s); logs in {work}")
    finally:
        stop_all([src, rec, fat])
        probe.close()
    lost = loss_report(out)
    analysed = int(re.search(r"final \(.*?(\d+) samples analysed", fat.log_path.read_text()).group(1))
    cpu_us = {p.log_path.stem: u / n_samples * 1e6 for p, u in zip((src, rec, fat), used, strict=True)}
    return n_samples / (done - t0), lost + (n_samples - analysed), cpu_us


def cpu_text(cpu_us) -> str:
    return ", ".join(f"{k} {v:.1f}" for k, v in cpu_us.items()) + f"; total {sum(cpu_us.values()):.1f} us"


def tiled_run(tile):
    """A long run file: one simulated cycle repeated `tile` times (times shifted), as write_run_mcap writes."""
    from flexrobot_sim.robot import load_robot
    from flexrobot_sim.simulate import simulate

    res = simulate(load_robot(), cycles=1)
    n = res.t_s.size - 1                                   # drop the repeated end sample
    out = SimpleNamespace(**vars(res))
    for k, v in vars(res).items():
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == res.t_s.size and k != "t_s":
            setattr(out, k, np.concatenate([v[:n]] * tile))
    out.t_s = np.arange(n * tile) / 1000.0
    out.cycle_end_s = [res.t_task_s * (k + 1) for k in range(tile - 1)]
    out.t_task_s = float(out.t_s[-1])
    return out


def bench_encode():
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    n, c = 50, 16
    values = np.random.default_rng(0).standard_normal((n, c))
    names = [f"link{i // 8 + 1}.root.c{i % 4 + 1}.sigma" for i in range(c)]
    offsets = np.arange(n) * 1_000_000
    reps = 300
    t0 = time.perf_counter()
    for _ in range(reps):
        cdr.encode_trajectory(10**9, names, offsets, positions=values)
    ours = (time.perf_counter() - t0) / reps
    t0 = time.perf_counter()
    for _ in range(reps):
        m = JointTrajectory(joint_names=names)
        m.header.stamp.sec = 1
        pts = []
        for i in range(n):
            p = JointTrajectoryPoint(positions=values[i].tolist())
            p.time_from_start.nanosec = int(offsets[i])
            pts.append(p)
        m.points = pts
        serialize_message(m)
    typed = (time.perf_counter() - t0) / reps
    return ours, typed


_BURN = ("import time, numpy as np; a = np.random.default_rng(0).random((200, 200)); t0 = time.perf_counter()\n"
         "for _ in range(300): np.linalg.solve(a, a)\nprint(time.perf_counter() - t0)")


def bench_core_capacity() -> float:
    """Effective parallel cores for single-threaded work: one CPU-bound process alone against two
    at once (2.0 on two free cores; less when the cores are shared, e.g. hyperthreads or load)."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")

    def burn(k):
        procs = [subprocess.Popen([sys.executable, "-c", _BURN], stdout=subprocess.PIPE, text=True, env=env)
                 for _ in range(k)]
        return max(float(p.communicate()[0]) for p in procs)

    alone = min(burn(1) for _ in range(2))
    return 2 * alone / burn(2)


def bench_marker_frames(n_frames: int = 300) -> float:
    """Wall s per display frame of the default robot: geometry + CDR, frames made a chunk at a time
    (sim_node: 30 frames per 1 s chunk)."""
    from flexrobot_sim.markers import MarkerSettings, MarkerStream
    from flexrobot_sim.robot import load_robot
    from flexrobot_sim.simulate import stream

    robot = load_robot()
    chunk = next(iter(stream(robot, chunk_s=CHUNK_S, cycles=1)))
    rows = {a: np.asarray(getattr(chunk, a)) for a in ("q_A_rad", "q_e", "ee_desired_m", "ee_actual_m")}
    t_ns = np.rint(np.asarray(chunk.t_s) * 1e9).astype(np.int64)
    frames = MarkerStream.for_run(chunk.robot_yaml, MarkerSettings())
    made, t0 = 0, time.perf_counter()
    while made < n_frames:
        frames.last_slot = None                          # (the same chunk again: its frames once more)
        made += len(frames.frames(t_ns, rows["q_A_rad"], rows["q_e"], rows["ee_desired_m"], rows["ee_actual_m"]))
    return (time.perf_counter() - t0) / made


def centre_line_s() -> float:
    """Wall s of one kinematics.centre_line call (the per-frame alternative to markers.py's batch)."""
    from flexrobot_sim.dynamics.kinematics import centre_line
    from flexrobot_sim.dynamics.model import build_model
    from flexrobot_sim.robot import load_robot

    model = build_model(load_robot())
    q = np.zeros(model.data.n)
    centre_line(q, model.data)
    t0 = time.perf_counter()
    for _ in range(200):
        centre_line(q, model.data)
    return (time.perf_counter() - t0) / 200


def reap(proc, timeout_s: float = 900.0) -> float:
    """Wait for a child to end (wait4, like Popen.wait) and return the CPU seconds (user + system,
    all threads) it used in its whole life, from its rusage."""
    deadline = time.monotonic() + timeout_s
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid == proc.pid:
            proc.returncode = os.waitstatus_to_exitcode(status)
            return usage.ru_utime + usage.ru_stime
        if time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"{proc.log_path.stem} did not end within {timeout_s:g} s")
        time.sleep(0.02)


def marker_chain_run(env, work, cycles: int, marker_rate_hz: float) -> dict:
    """sim_node -> recorder + fatigue_node (every subscriber matched before the start). Returns
    the sim's own samples / wall s (its end log line; reliable keep-all publishers wait for the
    slowest reader, so this is the chain's rate), its simulated s, and the CPU s each process
    used from the sim's "simulating" line to its exit (/proc/<pid>/stat at the line, the
    child's rusage at the end: the start-up of the processes is left out)."""
    out = work / "markers.mcap"
    rec = start("recorder_node", {"output": str(out)}, env, work)
    fat = start("fatigue_node", {"miner": "elementary", "publish_rate_hz": 10.0}, env, work)
    wait = [f"{topics.STRESS}=2", f"{topics.TASK_CYCLE}=2"] + [
        f"{t}=1" for t in topics.SIM_TOPICS if t not in (topics.STRESS, topics.TASK_CYCLE)]
    sim = start("sim_node", {"real_time_factor": 0.0, "wait_for_subscribers": wait, "cycles": cycles,
                             "marker_rate_hz": marker_rate_hz, "wait_timeout_s": 120.0}, env, work)
    procs = {"sim_node": sim, "recorder_node": rec, "fatigue_node": fat}
    cpu0 = None
    try:
        deadline = time.monotonic() + 900
        while cpu0 is None and sim.poll() is None and time.monotonic() < deadline:
            if log_has(sim, "simulating"):
                cpu0 = {k: cpu_s(p) for k, p in procs.items()}
            else:
                time.sleep(0.02)
        if cpu0 is None:
            raise RuntimeError(f"sim_node never started simulating: {sim.log_path.read_text()[-2000:]}")
        cpu = {"sim_node": reap(sim) - cpu0["sim_node"]}
        text = sim.log_path.read_text()
        m = re.search(r"simulated ([\d.]+) s in ([\d.]+) s wall .*?, (\d+) samples", text)
        if m is None:
            raise RuntimeError(f"sim_node did not finish: {text[-2000:]}")
        for k in ("recorder_node", "fatigue_node"):
            procs[k].send_signal(signal.SIGINT)
        for k in ("recorder_node", "fatigue_node"):
            cpu[k] = reap(procs[k], 60.0) - cpu0[k]
    finally:
        stop_all([p for p in procs.values() if p.returncode is None])
    sim_s = float(m.group(1))
    return {"rate": int(m.group(3)) / float(m.group(2)), "sim_s": sim_s,
            "cpu_per_sim_s": {k: v / sim_s for k, v in cpu.items()}}


def bench_marker_share(cycles: int, repeat: int = 5) -> tuple[float, float, float]:
    """In process, the median of `repeat` (CPU s, time.process_time: steadier than wall time on a
    shared machine): simulating `cycles` task cycles in sim_node's chunks, encoding them into the
    messages without markers, and with them (the two encodings alternate)."""
    from flexrobot_sim import streams
    from flexrobot_sim.markers import MarkerSettings, MarkerStream
    from flexrobot_sim.robot import load_robot
    from flexrobot_sim.simulate import stream

    robot = load_robot()
    runs = {"sim": [], "off": [], "on": []}
    for k in range(repeat):
        t0 = time.process_time()
        chunks = list(stream(robot, chunk_s=CHUNK_S, cycles=cycles))
        runs["sim"].append(time.process_time() - t0)
        for key in (("off", "on") if k % 2 == 0 else ("on", "off")):
            frames = MarkerStream.for_run(chunks[0].robot_yaml, MarkerSettings()) if key == "on" else None
            enc = streams.SimStreamEncoder.from_result(chunks[0], markers=frames)
            t0 = time.process_time()
            for c in chunks:
                enc.encode(c)
            enc.encode(None, final=True)
            runs[key].append(time.process_time() - t0)
    return tuple(float(np.median(runs[k])) for k in ("sim", "off", "on"))


def run_marker_frames(cycles: int) -> tuple[list[bytes], float]:
    """The CDR bytes of every display frame sim_node sends for `cycles` task cycles of the default
    robot at the default settings, and the simulated seconds they cover."""
    from flexrobot_sim.markers import MarkerSettings, MarkerStream
    from flexrobot_sim.robot import load_robot
    from flexrobot_sim.simulate import stream

    frames, sim_s = None, 0.0
    data = []
    for c in stream(load_robot(), chunk_s=CHUNK_S, cycles=cycles):
        frames = frames or MarkerStream.for_run(c.robot_yaml, MarkerSettings())
        t_ns = np.rint(np.asarray(c.t_s) * 1e9).astype(np.int64)
        data += [b for _, b in frames.frames(t_ns, c.q_A_rad, c.q_e, c.ee_desired_m, c.ee_actual_m)]
        sim_s = float(c.t_s[-1])
    return data, sim_s


def wait_idle(proc, quiet_s: float = 1.0, timeout_s: float = 120.0) -> float:
    """Poll the process's CPU seconds until they grow by at most two clock ticks in quiet_s (its
    queue is drained: an idle executor still wakes now and then); returns them."""
    deadline = time.monotonic() + timeout_s
    history = [(time.monotonic(), cpu_s(proc))]
    while time.monotonic() < deadline:
        time.sleep(0.1)
        history.append((time.monotonic(), cpu_s(proc)))
        old = [c for t, c in history if t <= history[-1][0] - quiet_s]
        if old and history[-1][1] - old[-1] <= 2.0 / os.sysconf("SC_CLK_TCK"):
            return history[-1][1]
    raise RuntimeError(f"{proc.log_path.stem} did not become idle")


def marker_transport_s(env, work, frames: list[bytes]) -> tuple[float, float]:
    """CPU s per display frame (a) publishing it from an rclpy node on sim_node's QoS, until every
    frame is acknowledged (process CPU, all threads: the DDS writer's included), and (b) receiving
    and writing it in a real recorder_node (its /proc CPU over the same window, until it is idle
    again, less its idle rate)."""
    import rclpy
    from visualization_msgs.msg import MarkerArray

    rec = start("recorder_node", {"output": str(work / "marker_transport.mcap")}, env, work)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("bench_marker_publisher", context=ctx)
    try:
        pub = node.create_publisher(MarkerArray, topics.ARM_MARKERS, stream_qos())
        deadline = time.monotonic() + 60
        while pub.get_subscription_count() < 1:
            if time.monotonic() > deadline or rec.poll() is not None:
                raise RuntimeError(f"the recorder did not subscribe: {rec.log_path.read_text()[-2000:]}")
            time.sleep(0.05)
        idle0 = wait_idle(rec)
        t_idle = time.monotonic()
        time.sleep(1.0)
        idle_rate = (cpu_s(rec) - idle0) / (time.monotonic() - t_idle)
        rec0, t0, p0 = cpu_s(rec), time.monotonic(), time.process_time()
        for data in frames:
            pub.publish(data)
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=120))
        publish_s = time.process_time() - p0
        rec1 = wait_idle(rec)
        receive_s = rec1 - rec0 - idle_rate * (time.monotonic() - t0)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        stop_all([rec])
    return publish_s / len(frames), receive_s / len(frames)


def bench_markers(args, base, work) -> None:
    """Section 5: the markers' cost per frame, and the sim chain with and without them."""
    per_frame, cl = bench_marker_frames(), centre_line_s()
    print(f"arm markers: {per_frame * 1e6:.0f} us per display frame (geometry + CDR, 30 frames per chunk) = "
          f"{per_frame * 30 * 1e6 / 1000:.2f} us per 1 kHz sample at 30 Hz; one kinematics.centre_line call "
          f"(the geometry alone, per frame) {cl * 1e6:.0f} us on this machine now")
    sim_s, off_s, on_s = bench_marker_share(args.cycles)
    print(f"  in sim_node's process (CPU s, median of 5): simulate {sim_s:.3f} s + encode {off_s:.3f} s; markers add "
          f"{on_s - off_s:.3f} s = {(on_s - off_s) / (sim_s + off_s) * 100:.1f} % of simulate + encode "
          f"(before DDS publishing)")
    on_hz = args.marker_rate
    runs = {on_hz: [], 0.0: []}
    for k in range(args.repeat):
        # pairs in ABBA order (on, off, off, on, ...): a load drifting across a pair cancels in its ratio
        order = (on_hz, 0.0) if k % 2 == 0 else (0.0, on_hz)
        for rate_hz in order:
            r = marker_chain_run(env_for(base + 1), work, args.cycles, rate_hz)
            runs[rate_hz].append(r)
            c = r["cpu_per_sim_s"]
            print(f"  markers {f'on ({on_hz:g} Hz)' if rate_hz else 'off':10s} run {k + 1}/{args.repeat}: "
                  f"{r['rate']:,.0f} samples/s; CPU s per sim s: sim_node {c['sim_node']:.3f}, recorder "
                  f"{c['recorder_node']:.3f}, fatigue {c['fatigue_node']:.3f}", flush=True)
    on, off = runs[on_hz], runs[0.0]

    def med(values):
        return float(np.median(values))

    rate_ratio = [a["rate"] / b["rate"] for a, b in zip(on, off, strict=True)]
    print(f"sim chain with markers at {on_hz:g} Hz against without, {args.repeat} interleaved pairs (median of the "
          f"per-pair ratios, [min, max]):")
    print(f"  throughput: x{med(rate_ratio):.3f} [{min(rate_ratio):.3f}, {max(rate_ratio):.3f}] "
          f"({(med(rate_ratio) - 1) * 100:+.1f} %; budget -5 %); medians {med([r['rate'] for r in on]):,.0f} "
          f"against {med([r['rate'] for r in off]):,.0f} samples/s")
    for k in ("sim_node", "recorder_node", "fatigue_node"):
        ratio = [a["cpu_per_sim_s"][k] / b["cpu_per_sim_s"][k] for a, b in zip(on, off, strict=True)]
        print(f"  {k} CPU s per sim s: x{med(ratio):.3f} [{min(ratio):.3f}, {max(ratio):.3f}] "
              f"({(med(ratio) - 1) * 100:+.1f} %); medians {med([r['cpu_per_sim_s'][k] for r in on]):.3f} "
              f"against {med([r['cpu_per_sim_s'][k] for r in off]):.3f}")
    total = [sum(a["cpu_per_sim_s"].values()) / sum(b["cpu_per_sim_s"].values()) for a, b in zip(on, off, strict=True)]
    print(f"  the three processes together, CPU s per sim s: x{med(total):.3f} [{min(total):.3f}, {max(total):.3f}] "
          f"({(med(total) - 1) * 100:+.1f} %)")
    # The account: the chain keeps both cores busy (its throughput is set by its total CPU per sim
    # s), so the markers' cost is the CPU they add in each process, measured part by part with
    # repetition, against the chain's CPU without them: a few % that the whole-chain runs above,
    # spread by the machine's load, cannot resolve.
    from flexrobot_sim.markers import MarkerSettings

    frames, frames_sim_s = run_marker_frames(args.cycles)
    # the run's frames repeated to at least 3000: the recorder's CPU is read in clock ticks (10 ms),
    # about 3 us per frame then, whatever --cycles
    publish_s, receive_s = marker_transport_s(env_for(base + 1), work, frames * -(-3000 // len(frames)))
    # the frames and the in-process share are made at the default rate: scaled to the rate of the runs above
    scale = on_hz / MarkerSettings().rate_hz
    per_sim_s = len(frames) / frames_sim_s * scale
    build = (on_s - off_s) / frames_sim_s * scale
    parts = {"geometry + CDR in sim_node": build, "publishing": publish_s * per_sim_s,
             "the recorder's receiving + writing": receive_s * per_sim_s}
    chain = med([sum(r["cpu_per_sim_s"].values()) for r in off])
    share = sum(parts.values()) / chain
    print(f"the markers' CPU account at {on_hz:g} Hz ({per_sim_s:.0f} frames per sim s, "
          f"{np.mean([len(f) for f in frames]) / 1e3:.1f} kB each): "
          + ", ".join(f"{k} {v * 1e3:.2f} ms" for k, v in parts.items())
          + f" per sim s; per frame: publishing {publish_s * 1e6:.0f} us, recorder {receive_s * 1e6:.0f} us")
    print(f"  = {sum(parts.values()) * 1e3:.2f} ms per sim s against the chain's {chain * 1e3:.1f} ms without markers "
          f"(median of the runs above): {share * 100:.1f} % more CPU, throughput x{1 / (1 + share):.3f} on the "
          f"saturated cores (budget -5 %)")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=10, help="task cycles for the sim runs")
    ap.add_argument("--tile", type=int, default=25, help="cycles in the played file")
    ap.add_argument("--timeout", type=float, default=300.0, help="give up on a chain after, s")
    ap.add_argument("--repeat", type=int, default=3, help="sim chain runs (the machine is noisy: median)")
    ap.add_argument("--only", choices=("markers",), help="run only this part")
    ap.add_argument("--marker-rate", type=float, default=30.0, metavar="HZ",
                    help="marker_rate_hz of the runs with markers (default 30, sim_node's default)")
    args = ap.parse_args()
    Probe.timeout_s = args.timeout
    base = 1 + os.getpid() % 90
    work = Path(tempfile.mkdtemp(prefix="ros_bench_"))
    n_points = 8
    if args.only == "markers":
        bench_markers(args, base, work)
        return

    print(f"effective parallel cores (2 CPU-bound processes): {bench_core_capacity():.2f} of 2")
    lib = bench_library_rtf(args.cycles)
    node_rtf = bench_sim_node_rtf(args.cycles, env_for(base), work)
    print(f"sim RTF ({args.cycles} cycles, as fast as possible): sim_node {node_rtf:.2f}  |  "
          f"library simulate.stream {lib:.2f}  |  ratio node/library {node_rtf / lib:.2f}")

    from flexrobot_sim.robot import load_robot
    from flexrobot_sim.simulate import Simulator

    n = Simulator(load_robot(), rate_hz=1000.0, cycles=args.cycles).n_total
    runs = []
    for k in range(args.repeat):
        rate, lost, cpu_us = bench_chain("sim_node", env_for(base + 1), work, n_samples=n, t_last_s=(n - 1) / 1000,
                                         extra={"cycles": args.cycles})
        runs.append((rate, lost, cpu_us))
        print(f"sim_node -> recorder + fatigue_node, run {k + 1}/{args.repeat} (batch {DEFAULT_BATCH}): "
              f"{rate:,.0f} stress samples/s ({rate * n_points:,.0f} point samples/s), lost {lost}")
        print(f"  CPU per stress sample: {cpu_text(cpu_us)} (2 cores: 100 us/sample = 20,000/s)")
    rates = sorted(r[0] for r in runs)
    print(f"sim_node -> recorder + fatigue_node: median {rates[len(rates) // 2]:,.0f} stress samples/s "
          f"(min {rates[0]:,.0f}, max {rates[-1]:,.0f}), lost {sum(r[1] for r in runs)} over {args.repeat} runs; "
          f"target 20,000: x{rates[len(rates) // 2] / 20000:.2f}")
    print(f"  effective parallel cores after these runs: {bench_core_capacity():.2f} of 2 (the chain needs "
          f"~1.3 cores at 20,000/s)")
    rate, lost, cpu_us = bench_chain("sim_node", env_for(base + 1), work, n_samples=n, t_last_s=(n - 1) / 1000,
                                     extra={"cycles": args.cycles, "batch_size": 50})
    print(f"  the same with batch_size 50: {rate:,.0f} stress samples/s, lost {lost}; CPU per sample: {cpu_text(cpu_us)}")

    from flexrobot_sim.bag import write_run_mcap

    run = tiled_run(args.tile)
    for batch in (DEFAULT_BATCH, 200):
        path = work / f"tiled_{batch}.mcap"
        write_run_mcap(path, run, batch_size=batch)
        m = run.t_s.size
        rate, lost, cpu_us = bench_chain("player_node", env_for(base + 2 + batch % 7), work, n_samples=m,
                                 t_last_s=float(run.t_s[-1]), extra={"bag": str(path)})
        print(f"player_node -> recorder + fatigue_node, batch {batch}: {rate:,.0f} stress samples/s "
              f"({rate * n_points:,.0f} point samples/s), lost {lost}; target 20,000: x{rate / 20000:.2f}")
        print(f"  CPU per stress sample: {cpu_text(cpu_us)}")

    ours, typed = bench_encode()
    print(f"encode a 50-sample stress batch: flexrobot cdr {ours * 1e6:.0f} us  |  rclpy typed + serialize "
          f"{typed * 1e6:.0f} us  |  speed-up x{typed / ours:.1f}")
    bench_markers(args, base, work)


if __name__ == "__main__":
    main()
