"""fatigue_node: the streaming critical-plane analysis (Algorithm 2) of the stress topic.

Subscribes to topics.STRESS (raw, reliable keep-all: nothing is dropped), feeds one
DamageAccumulator per critical point and publishes per point the damage, critical angle,
lifetime, analysed duration and cycle count:
  - topics.FATIGUE, a JointTrajectory with one point, channels <point>.<FATIGUE_SUFFIXES>;
    header.stamp = sim time of the last sample analysed;
  - topics.DIAGNOSTICS, a DiagnosticArray with one status per point: OK / WARN / ERROR when the
    consumed life reaches warn_consumed / error_consumed. Consumed life = the damage D of the
    analysed history, or, with design_life_s > 0, design_life_s / lifetime_s (the fraction of the
    fatigue life a design life at this duty would consume).
Both are published at publish_rate_hz (wall clock, when there is new data) and at the end of
every task cycle (topics.TASK_CYCLE), once the cycle's last sample has been analysed. From the
first completed task cycle on, the published estimate is the periodic steady state of the last
completed cycle (flexrobot_fatigue.periodic: damage per cycle, t_task_s = t_cycle, lifetime =
t_cycle / D_cycle), as `flexrobot fatigue` gives for a run that marks its cycles; before it, the
whole history so far. The lifetime monitor, not this node, accumulates the true service history.

Materials per point come from the run description (topics.RUN_INFO) unless the parameter
material names one for all; stresses wait for it up to run_info_timeout_s, then the default
material is used, as `flexrobot fatigue` does for an MCAP without point materials.

With replay_file set, the stresses come from that MCAP (replay.read_stress_series) instead of the
topic and the same outputs are published (the final result, at publish_rate_hz).

With replay_file set, the node exits (code 0) once the file's result is published, logging it.

Runs (README, topic contract): a run starts with a RUN_INFO start description (the node then
analyses that run from scratch), never because a stamp went back. Malformed stress messages
(undecodable, unknown channel, wrong value count, NaN or inf, a run id in header.frame_id other
than the current run's, times not after the run's last sample) are rejected with a warning on
arrival and counted; the damage state is untouched.
Accepted samples are fed to the accumulators in blocks of feed_block_samples (an accumulator's
cost per call is mostly fixed) and always before an output is computed; as any split gives the
same damage bit for bit, the outputs do not depend on it.
"""

import math
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Header, String
from trajectory_msgs.msg import JointTrajectory

from flexrobot_common import cdr, ros_node, ros_params, topics
from flexrobot_common.errors import UserError
from flexrobot_fatigue.accumulator import DamageAccumulator, check_times
from flexrobot_fatigue.material import DEFAULT_MATERIAL
from flexrobot_fatigue.nodes import fatigue_params, stress_input
from flexrobot_fatigue.periodic import PeriodicEstimate
from flexrobot_fatigue.replay import read_stress_series


class FatigueAnalysis(fatigue_params.AnalysisCore):
    """The ROS-free core: materials, accumulators, message checks, outputs."""

    def __init__(self, *, material: str = "", angles_deg=None, haigh: str = "fkm", miner: str = "original",
                 materials_path: str | None = None, feed_block_samples: int = 1000):
        super().__init__(material=material, angles_deg=angles_deg, haigh=haigh, miner=miner,
                         materials_path=materials_path)
        if int(feed_block_samples) < 1:
            raise UserError(f"feed_block_samples must be >= 1, got {feed_block_samples}")
        self.feed_block_samples = int(feed_block_samples)
        # accepted samples not yet fed: (t_s, sigma, tau) chunks, columns in _pending_points order
        self._pending: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._pending_points: list[str] = []
        self._pending_samples = 0
        self._last_t_s: float | None = None           # the float time the accumulators last got
        self.last_t_ns: int | None = None
        self.dt_ns = 0

        # the published estimate: the last completed task cycle as the periodic steady state
        self.periodic = PeriodicEstimate(angles_deg=self.angles_deg, haigh=haigh, miner=miner)

    def material_for(self, point: str):
        name = self.material or (self.point_materials or {}).get(point) or DEFAULT_MATERIAL
        if name not in self.materials:
            raise UserError(f"unknown material {name!r} for point {point!r} "
                            f"(known: {', '.join(sorted(self.materials))})")
        return self.materials[name]

    def _new_run(self, points) -> None:
        accs = {p: DamageAccumulator(self.material_for(p), angles_deg=self.angles_deg, haigh=self.haigh,
                                     miner=self.miner, name=p) for p in points}
        self.flush()
        self.accs = accs
        self.run_start_ns = None
        self.last_t_ns = None
        self._last_t_s = None
        self.runs += 1
        self.periodic.reset()

    def start_run(self, run_id: str, points) -> None:
        """A run description arrived (stress_input.StressInput.take_run_info): analyse a new run of
        these points from scratch."""
        self._new_run(list(points))                   # (UserError before any change: unknown material)
        self.checker.set_points(points)
        self.run_id = run_id

    def feed_message(self, data) -> int:
        """Check and feed one raw STRESS message; returns samples fed, ValueError if rejected
        (another run's id, a stamp not after the run's last sample, a malformed message)."""
        msg = stress_input.decode_stress(data)
        batch = self.checker.check(msg, self.last_t_ns, self.run_id)
        if not self.accs:                         # (no run info came: the first message's points)
            self._new_run(batch.points)
        if self.run_id is None and msg.frame_id:  # (nor an id: the first message's)
            self.run_id = msg.frame_id
        self.feed(batch.points, batch.t_ns, batch.sigma_pa, batch.tau_pa)
        return batch.t_ns.size

    def feed(self, points, t_ns, sigma_pa, tau_pa) -> None:
        """Feed checked samples: t_ns (n,) increasing ints, sigma/tau (n, p) in points order.
        They wait until feed_block_samples are pending (an accumulator's cost per call is mostly
        fixed; any split gives the same result bit for bit) or a result is read; samples,
        messages and last_t_ns count them at once."""
        t_s = np.asarray(t_ns, dtype=np.int64) * 1e-9       # as replay.read_stress_series computes it
        check_times(t_s, self._last_t_s)                     # what the accumulators would reject, now
        if points != self._pending_points:
            self.flush()
            self._pending_points = list(points)
        self._pending.append((t_s, sigma_pa, tau_pa))
        self._pending_samples += t_s.size
        self.periodic.feed(points, t_s, sigma_pa, tau_pa)
        self._last_t_s = float(t_s[-1])
        if self.run_start_ns is None:
            self.run_start_ns = int(t_ns[0])
        if len(t_ns) > 1:
            self.dt_ns = int(t_ns[1] - t_ns[0])
        self.last_t_ns = int(t_ns[-1])
        self.samples += len(t_ns)
        self.messages += 1
        if self._pending_samples >= self.feed_block_samples:
            self.flush()

    def flush(self) -> None:
        """Feed the buffered samples to the accumulators."""
        if not self._pending:
            return
        pending, self._pending, self._pending_samples = self._pending, [], 0
        t_s = np.concatenate([c[0] for c in pending])
        sigma = np.concatenate([c[1] for c in pending]).T
        tau = np.concatenate([c[2] for c in pending]).T
        for j, p in enumerate(self._pending_points):
            self.accs[p].feed(t_s, sigma[j], tau[j])

    def results(self) -> dict:
        """Every point's result over all samples accepted so far."""
        self.flush()
        return {p: acc.result() for p, acc in self.accs.items()}

    def close_cycle(self, end_ns: int) -> dict:
        """The task cycle ending at end_ns is complete (its samples fed): its damage per cycle
        becomes the estimate (periodic.PeriodicEstimate); returns it ({}: too short to count)."""
        return self.periodic.cycle_end(end_ns * 1e-9, self.material_for)

    def estimate(self) -> dict:
        """What the node publishes: the periodic steady state of the last completed task cycle
        (damage per cycle, t_task_s = t_cycle, lifetime = t_cycle / D_cycle), before the first
        cycle end the whole history so far."""
        return dict(self.periodic.results) if self.periodic.results else self.results()

    @staticmethod
    def consumed(result, design_life_s: float) -> float:
        if design_life_s > 0:
            return design_life_s / result.lifetime_s if result.lifetime_s > 0 else math.inf
        return float(result.damage)

    def fatigue_bytes(self, results) -> bytes:
        names, values = [], []
        for p, r in results.items():
            names += [f"{p}.{s}" for s in topics.FATIGUE_SUFFIXES]
            values += [r.damage, math.radians(r.critical_angle_deg), r.lifetime_s, r.t_task_s, r.cycles,
                       r.utilisation]
        return cdr.encode_trajectory(self.last_t_ns or 0, names, [0], positions=np.array([values]))


class FatigueNode:
    def __init__(self, node, executor):
        self.node, self.executor = node, executor
        self.log = node.get_logger()
        p = ros_params.param
        analysis = fatigue_params.analysis_params(node)
        self.rate_hz = float(p(node, "publish_rate_hz", 1.0,
                               "publish rate (wall, Hz) when there is new data; 0 = at task-cycle ends only"))
        self.warn = float(p(node, "warn_consumed", 0.5, "WARN when the consumed life reaches this fraction"))
        self.error = float(p(node, "error_consumed", 1.0, "ERROR when the consumed life reaches this fraction"))
        self.design_life_s = float(p(node, "design_life_s", 0.0,
                                     "> 0: consumed life = design_life_s / lifetime_s instead of the damage"))
        self.replay_file = p(node, "replay_file", "", "read the stresses from this MCAP instead of the topic")
        # (replay_file only: hold the result until its consumers are matched, '<topic>=<count>')
        self.wait, self.wait_timeout_s, self.ack_timeout_s = ros_params.delivery_params(node)
        self.run_info_timeout_s = float(p(node, "run_info_timeout_s", 5.0,
                                          "wait this long (wall s) for the point materials, then use the default"))
        self.hardware_id = p(node, "hardware_id", "flexrobot", "DiagnosticStatus.hardware_id")
        block = int(p(node, "feed_block_samples", 1000,
                      "feed the accumulators in blocks of at least this many samples (1 = every message): "
                      "less overhead per sample, the same results (fed before every output)"))
        self.core = FatigueAnalysis(**analysis, feed_block_samples=block)
        fatigue_params.load_kernels(self.core.materials)
        self.work = ros_node.WorkCounter()
        self.input = stress_input.StressInput(self.core, self.log, self.work, self.run_info_timeout_s, self._fed)
        self.cycle_ends: list[tuple[int, str]] = []
        self.dirty = False
        self.published = 0

        self.pub_fatigue = node.create_publisher(JointTrajectory, topics.FATIGUE, ros_node.output_qos())
        self.pub_diag = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, ros_node.output_qos())
        if self.replay_file:
            self._replay()
        else:
            node.create_subscription(JointTrajectory, topics.STRESS, self.input.on_stress, ros_node.stream_qos(), raw=True)
            node.create_subscription(Header, topics.TASK_CYCLE, self._on_cycle, ros_node.stream_qos(), raw=True)
            node.create_subscription(String, topics.RUN_INFO, self._on_run_info, ros_node.run_info_reader_qos())
            self.log.info(f"listening on {topics.STRESS}, {topics.TASK_CYCLE} and {topics.RUN_INFO}; publishing "
                          f"{topics.FATIGUE} and {topics.DIAGNOSTICS}")
        self.jobs = [ros_node.Every(1.0 / self.rate_hz if self.rate_hz > 0 else 1.0, self._on_timer)]

    # -- inputs --------------------------------------------------------------------------------
    def _replay(self) -> None:
        # the node has no allow_truncated: a cut recording is analysed by the CLI on request
        series = read_stress_series(self.replay_file, truncated_hint="analyse its intact messages with "
                                    "`flexrobot fatigue --allow-truncated FILE`")
        self.core.point_materials = dict(series.point_materials)
        t_ns = np.rint(series.t_s * 1e9).astype(np.int64)
        self.core._new_run(series.point_names)
        t_s = series.t_s
        for j, p in enumerate(series.point_names):      # the exact times the replay reader computed
            self.core.accs[p].feed(t_s, series.sigma_pa[:, j], series.tau_pa[:, j])
        self.core.periodic.feed(series.point_names, t_s, series.sigma_pa, series.tau_pa)
        for end_s in series.cycle_end_s if series.cycle_end_s is not None else ():
            self.core.periodic.cycle_end(float(end_s), self.core.material_for)
        self.core.run_start_ns, self.core.last_t_ns = int(t_ns[0]), int(t_ns[-1])
        self.core.samples, self.core.messages = t_s.size, series.messages_read
        self.log.info(f"replayed {series.messages_read} stress messages ({series.duration_s:.3f} s) "
                      f"from {self.replay_file}")
        self.dirty = True                              # (finish() publishes the result)

    def _on_run_info(self, msg) -> None:
        info = self.input.take_run_info(msg)
        if info is None:
            return
        if info["new_run"]:
            self.cycle_ends.clear()                   # (the previous run's, not yet reached)
        self.input.flush()
        if info.get("final"):
            self.publish()

    def _fed(self) -> None:
        self.dirty = True
        self._check_cycles()

    def _on_cycle(self, data) -> None:
        self.work.tick()
        try:
            end_ns, index = cdr.decode_header(data)
        except (ValueError, UnicodeDecodeError):
            self.log.warning("ignoring an undecodable task-cycle message")
            return
        self.cycle_ends.append((end_ns, index))
        self._check_cycles()

    def _check_cycles(self) -> None:
        last = self.core.last_t_ns
        while self.cycle_ends and last is not None and last >= self.cycle_ends[0][0] - self.core.dt_ns // 2:
            end_ns, index = self.cycle_ends.pop(0)
            self.core.close_cycle(end_ns)
            results = self.publish()
            self.log.info(f"task cycle {index} ended at t = {end_ns / 1e9:.3f} s: " + self._summary(results))

    def _on_timer(self) -> None:
        self.input.check_timeout()
        if self.rate_hz > 0 and (self.dirty or self.replay_file):
            self.publish()

    # -- outputs -------------------------------------------------------------------------------
    def _summary(self, results=None) -> str:
        res = self.core.estimate() if results is None else results
        return ", ".join(f"{p}: D = {r.damage:.4g}, life {r.lifetime_s / 3600:.4g} h" for p, r in res.items())

    def publish(self) -> dict:
        """Publish the results of everything analysed so far; returns them ({} before any data)."""
        if not self.core.accs:
            return {}

        results = self.core.estimate()
        history = self.core.results() if self.core.periodic.results else results
        self.pub_fatigue.publish(self.core.fatigue_bytes(results))
        arr = DiagnosticArray()
        sec, nsec = cdr.split_ns(self.core.last_t_ns or 0)
        arr.header.stamp.sec, arr.header.stamp.nanosec = sec, nsec
        for p, r in results.items():
            # consumed: the steady-state lifetime against the design life, or the history's damage
            consumed = self.core.consumed(r if self.design_life_s > 0 else history[p], self.design_life_s)
            level = fatigue_params.level_for(consumed, self.warn, self.error)
            life_h = r.lifetime_s / 3600.0
            st = DiagnosticStatus(level=bytes([level]), name=f"flexrobot/fatigue/{p}", hardware_id=self.hardware_id)
            st.message = (f"{['OK', 'WARN', 'ERROR'][level]}: consumed {consumed:.3g}, D = {r.damage:.4g} over "
                          f"{r.t_task_s:.4g} s, lifetime {life_h:.4g} h")
            values = {"damage": r.damage, "critical_angle_deg": r.critical_angle_deg, "lifetime_s": r.lifetime_s,
                      "lifetime_h": life_h, "t_task_s": r.t_task_s, "cycles": r.cycles, "consumed": consumed}
            st.values = [KeyValue(key=k, value=repr(float(v))) for k, v in values.items()]
            st.values.append(KeyValue(key="material", value=r.material))
            arr.status.append(st)
        self.pub_diag.publish(arr)
        self.dirty = False
        self.published += 1
        return results

    def finish(self) -> None:
        if self.input.waiting:
            self.core.point_materials = self.core.point_materials or {}
            self.input.flush()
        if self.replay_file:
            received = f"replayed {self.core.messages} stress messages from {self.replay_file}"
        else:
            received = (f"received {self.input.received} stress messages ({self.core.rejected} rejected) and "
                        f"{self.input.run_infos} run descriptions; run {self.core.run_id or '(no id)'}")
        if self.core.accs:
            self.publish()
            self.log.info(f"final ({received}, {self.core.samples} samples analysed): " + self._summary())
        else:
            self.log.warning(f"final: nothing analysed ({received})")


def _serve(node, executor, stop) -> None:
    fat = FatigueNode(node, executor)
    outputs = {topics.FATIGUE: fat.pub_fatigue, topics.DIAGNOSTICS: fat.pub_diag}
    if fat.replay_file:                           # (a replay is complete once read: publish and exit)
        ros_node.wait_for_subscribers(node, executor, outputs, fat.wait, fat.wait_timeout_s, stop)
    else:
        ros_node.serve_until_stopped(node, executor, stop, fat.work, jobs=fat.jobs)
    fat.input.closing = True
    fat.finish()
    ros_node.wait_acked(outputs, fat.ack_timeout_s if fat.replay_file else 2.0, stop=stop)


def main(args=None):
    return ros_node.run_node("fatigue_node", _serve, args)


if __name__ == "__main__":
    sys.exit(main())
