"""lifetime_monitor: the fatigue damage of one robot over its whole service life, across runs
and restarts.

It feeds every stress sample (topics.STRESS) into one DamageAccumulator per critical point on a
service-time axis: runs are laid end to end (a run starts with a RUN_INFO start description, see
stress_input.StressInput; its first sample follows the previous run's last by one sample period), so
rainflow cycles that close across runs are counted as in one long history. The points of the
service life come from the first run description (or the saved state), never from a stress
message; messages naming other points, of another run id, or stamped at or before the run's
last sample are rejected and counted, the state untouched. After every update
the complete state (accumulators with their rainflow residues via to_state, run bookkeeping) is
saved durably and atomically (state_file.save_state) to the state_file parameter; an update is
the stress messages that were already waiting when the previous save finished (one message when
the monitor keeps up, at most max_update_s of work under load), so a kill -9 loses at most the
update in flight and the file always holds a consistent state. With no state_file given it is
lifetime_state.json in the user data directory (paths.user_data_dir), never the current
directory; its directory must be writable at start.

Published (after every update and at publish_rate_hz):
  - topics.LIFETIME, a JointTrajectory with one point, channels topics.LIFETIME_CHANNELS:
    damage_max = max over the points of the Miner damage D over the service time;
    service_time_s = the service time analysed; with the fatigue life t_f = service_time_s / D
    and the usable life L = min(t_f, design_life_s) (t_f alone when design_life_s is 0):
    consumed_fraction = service_time_s / L = max(D, service_time_s / design_life_s) and
    remaining_life_s = L - service_time_s (>= 0; inf when D = 0 and no design life).
  - topics.DIAGNOSTICS, one status: OK / WARN / ERROR at warn_consumed / error_consumed.
"""

import math
import sys
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from flexrobot_common import cdr, ros_node, ros_params, topics
from flexrobot_common.errors import UserError
from flexrobot_common.paths import user_data_dir
from flexrobot_fatigue import state_file
from flexrobot_fatigue.accumulator import DamageAccumulator
from flexrobot_fatigue.material import DEFAULT_MATERIAL
from flexrobot_fatigue.nodes import fatigue_params, stress_input

STATE_FORMAT = "flexrobot.lifetime_monitor"
STATE_VERSION = 1


class ServiceLife(fatigue_params.AnalysisCore):
    """ROS-free core: the service-life accumulators and their persistent state."""

    def __init__(self, *, material: str = "", angles_deg=None, haigh="fkm", miner="original",
                 materials_path: str | None = None, design_life_s: float = 0.0):
        super().__init__(material=material, angles_deg=angles_deg, haigh=haigh, miner=miner,
                         materials_path=materials_path, adopt_points=False)
        self.design_life_s = float(design_life_s)
        self.run_new = True                # the current run has no accepted sample yet
        self.offset_s = 0.0                # service time = offset_s + sim time of the run
        self.run_last_ns: int | None = None
        self.dt_s = 0.0

    def _material(self, point: str):
        name = self.material or (self.point_materials or {}).get(point) or DEFAULT_MATERIAL
        if name not in self.materials:
            raise UserError(f"unknown material {name!r} for point {point!r}")
        return self.materials[name]

    # -- state ---------------------------------------------------------------------------------
    def to_state(self) -> dict:
        return {
            "format": STATE_FORMAT, "version": STATE_VERSION,
            "points": list(self.accs),
            "accumulators": {p: acc.to_state() for p, acc in self.accs.items()},
            "offset_s": self.offset_s.hex(), "dt_s": self.dt_s.hex(),
            "run_start_ns": self.run_start_ns, "run_last_ns": self.run_last_ns,
            "run_id": self.run_id, "run_new": self.run_new,
            "runs": self.runs, "messages": self.messages, "samples": self.samples, "rejected": self.rejected,
        }

    def restore(self, state: dict) -> None:
        if state.get("format") != STATE_FORMAT or state.get("version") != STATE_VERSION:
            raise UserError(f"state file is not a {STATE_FORMAT} version {STATE_VERSION} state")
        try:
            points = list(state["points"])
            self.accs = {p: DamageAccumulator.from_state(state["accumulators"][p]) for p in points}
            self.offset_s = float.fromhex(state["offset_s"])
            self.dt_s = float.fromhex(state["dt_s"])
            self.run_start_ns, self.run_last_ns = state["run_start_ns"], state["run_last_ns"]
            self.runs, self.messages = int(state["runs"]), int(state["messages"])
            self.samples, self.rejected = int(state["samples"]), int(state["rejected"])
            run_id = state.get("run_id")            # (absent in states saved before run ids)
            self.run_id = None if run_id is None else str(run_id)
            self.run_new = bool(state.get("run_new", self.run_last_ns is None))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise UserError(f"lifetime state is malformed: {exc}") from None
        if points:
            self.checker.set_points(points)

    # -- feeding -------------------------------------------------------------------------------
    def start_run(self, run_id: str, points) -> None:
        """A run description arrived (stress_input.StressInput.take_run_info): the next accepted sample
        starts a new run. The first one fixes the service life's points; a later one naming
        other points leaves them: that run's messages are then rejected."""
        if not self.accs:
            self.accs = {p: DamageAccumulator(self._material(p), angles_deg=self.angles_deg, haigh=self.haigh,
                                              miner=self.miner, name=p) for p in points}
            self.checker.set_points(list(points))
        self.run_id = run_id
        self.run_new = True

    def feed_message(self, data) -> int:
        """Check and feed one raw STRESS message (ValueError when rejected, state untouched)."""
        msg = stress_input.decode_stress(data)
        new_run = self.run_new
        batch = self.checker.check(msg, None if new_run else self.run_last_ns, self.run_id)
        t_run_s = batch.t_ns * 1e-9
        if len(t_run_s) > 1:
            dt = float(t_run_s[1] - t_run_s[0])
        else:
            dt = self.dt_s
        if new_run:
            last = next(iter(self.accs.values())).t_last_s
            offset = 0.0 if last is None else last + (dt or 1e-3) - float(t_run_s[0])
        else:
            offset = self.offset_s
        t_service = offset + t_run_s
        for j, p in enumerate(batch.points):
            self.accs[p].feed(t_service, batch.sigma_pa[:, j], batch.tau_pa[:, j])
        if new_run:
            self.offset_s = offset
            self.run_start_ns = int(batch.t_ns[0])
            self.runs += 1
            self.run_new = False
        if self.run_id is None and msg.frame_id:   # (a saved state from before run ids)
            self.run_id = msg.frame_id
        self.dt_s = dt
        self.run_last_ns = int(batch.t_ns[-1])
        self.messages += 1
        self.samples += batch.t_ns.size
        return batch.t_ns.size

    # -- outputs -------------------------------------------------------------------------------
    def status(self) -> dict:
        results = {p: acc.result() for p, acc in self.accs.items()}
        if results:
            critical = max(results, key=lambda p: results[p].damage)
            damage = float(results[critical].damage)
            service = float(results[critical].t_task_s)
        else:
            critical, damage, service = "", 0.0, 0.0
        fatigue_life = service / damage if damage > 0 else math.inf
        usable = min(fatigue_life, self.design_life_s) if self.design_life_s > 0 else fatigue_life
        consumed = service / usable if usable > 0 else (0.0 if service == 0 else math.inf)
        if math.isinf(usable):
            consumed = 0.0
        remaining = max(0.0, usable - service)
        return {"consumed_fraction": consumed, "remaining_life_s": remaining, "service_time_s": service,
                "damage_max": damage, "critical_point": critical, "fatigue_life_s": fatigue_life,
                "design_life_s": self.design_life_s, "runs": self.runs, "messages": self.messages,
                "samples": self.samples, "rejected": self.rejected}

    def lifetime_bytes(self, status: dict, stamp_ns: int) -> bytes:
        values = [status[c] for c in topics.LIFETIME_CHANNELS]
        return cdr.encode_trajectory(stamp_ns, list(topics.LIFETIME_CHANNELS), [0], positions=np.array([values]))


class MonitorNode:
    def __init__(self, node):
        self.node = node
        self.log = node.get_logger()
        p = ros_params.param
        path = p(node, "state_file", "", "where the service-life state is persisted "
                                           "('' = lifetime_state.json in the user data directory)")
        if not path:
            path = str(user_data_dir() / "lifetime_state.json")
        self.path = str(Path(path).absolute())
        design = float(p(node, "design_life_s", 20000 * 3600.0, "design service life, s (0 = none)"))
        analysis = fatigue_params.analysis_params(node)
        self.warn = float(p(node, "warn_consumed", 0.8, "WARN when the consumed life fraction reaches this"))
        self.error = float(p(node, "error_consumed", 1.0, "ERROR when the consumed life fraction reaches this"))
        self.rate_hz = float(p(node, "publish_rate_hz", 1.0, "republish rate (wall, Hz)"))
        self.max_update_s = float(p(node, "max_update_s", 0.05, "at most this much work (wall s) per saved update"))
        self.hardware_id = p(node, "hardware_id", "flexrobot", "DiagnosticStatus.hardware_id")
        self.run_info_timeout_s = float(p(node, "run_info_timeout_s", 5.0,
                                          "wait this long (wall s) for the point materials, then use the default"))
        self.life = ServiceLife(**analysis, design_life_s=design)
        fatigue_params.load_kernels(self.life.materials)
        self._save = state_file.save_state
        saved = state_file.load_state(self.path)
        state_file.check_writable(self.path)
        if saved is not None:
            self.life.restore(saved)
            self.log.info(f"resumed from {self.path}: {self.life.runs} run(s), {self.life.samples} samples")
        else:
            self.log.info(f"new service life, state file {self.path}")
        self.work = ros_node.WorkCounter()
        self.input = stress_input.StressInput(self.life, self.log, self.work, self.run_info_timeout_s, self._fed)
        self.dirty = False
        self.saves = 0

        self.pub_life = node.create_publisher(JointTrajectory, topics.LIFETIME, ros_node.output_qos())
        self.pub_diag = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, ros_node.output_qos())
        node.create_subscription(JointTrajectory, topics.STRESS, self.input.on_stress, ros_node.stream_qos(), raw=True)
        node.create_subscription(String, topics.RUN_INFO, self._on_run_info, ros_node.run_info_reader_qos())
        self.jobs = [ros_node.Every(1.0 / self.rate_hz if self.rate_hz > 0 else 1.0, self._on_timer)]
        self.log.info(f"listening on {topics.STRESS} and {topics.RUN_INFO}; publishing {topics.LIFETIME} "
                      f"and {topics.DIAGNOSTICS}")

    def _on_timer(self) -> None:
        self.input.check_timeout()
        if self.rate_hz > 0:
            self.publish()

    def _on_run_info(self, msg) -> None:
        if self.input.take_run_info(msg) is not None:
            self.input.flush()

    def _fed(self) -> None:
        self.dirty = True

    def update(self, executor) -> None:
        """Take what is waiting (bounded by max_update_s), then persist and publish once."""
        if not self.dirty:
            return
        deadline = time.monotonic() + self.max_update_s
        while time.monotonic() < deadline:
            before = self.work.n
            executor.spin_once(timeout_sec=0)
            if self.work.n == before:
                break
        self.persist()
        self.publish()

    def persist(self) -> None:
        if self.dirty:
            self._save(self.path, self.life.to_state())
            self.saves += 1
            self.dirty = False

    def publish(self) -> None:
        if not self.life.accs:
            return
        st = self.life.status()
        stamp = self.life.run_last_ns or 0
        self.pub_life.publish(self.life.lifetime_bytes(st, stamp))
        arr = DiagnosticArray()
        arr.header.stamp.sec, arr.header.stamp.nanosec = cdr.split_ns(stamp)
        level = fatigue_params.level_for(st["consumed_fraction"], self.warn, self.error)
        status = DiagnosticStatus(level=bytes([level]), name="flexrobot/lifetime", hardware_id=self.hardware_id)
        status.message = (f"{['OK', 'WARN', 'ERROR'][level]}: consumed {st['consumed_fraction']:.3g} of the life, "
                          f"remaining {st['remaining_life_s'] / 3600:.4g} h after {st['service_time_s'] / 3600:.4g} h")
        status.values = [KeyValue(key=k, value=str(v) if isinstance(v, str) else repr(float(v))) for k, v in st.items()]
        status.values.append(KeyValue(key="state_file", value=str(self.path)))
        arr.status.append(status)
        self.pub_diag.publish(arr)


def _serve(node, executor, stop) -> None:
    mon = MonitorNode(node)
    ros_node.serve_until_stopped(node, executor, stop, mon.work, jobs=mon.jobs, each=lambda: mon.update(executor))
    mon.input.closing = True
    mon.persist()
    mon.publish()
    ros_node.wait_acked({topics.LIFETIME: mon.pub_life, topics.DIAGNOSTICS: mon.pub_diag})
    st = mon.life.status()
    node.get_logger().info(f"stopped: received {mon.input.received} stress messages ({mon.life.rejected} "
                           f"rejected in this service life) and {mon.input.run_infos} run descriptions; "
                           f"damage {st['damage_max']:.4g} at {st['critical_point'] or '-'}, "
                           f"consumed {st['consumed_fraction']:.4g}, {mon.saves} saves to {mon.path}")


def main(args=None):
    return ros_node.run_node("lifetime_monitor", _serve, args)


if __name__ == "__main__":
    sys.exit(main())
