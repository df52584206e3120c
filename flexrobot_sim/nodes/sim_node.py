"""sim_node: runs the representative load case of a robot and streams it on the topics of
topics.py (messages built by streams.py, published as raw CDR bytes).

It steps on sim time, not on wall timers: the simulation is advanced chunk by chunk
(simulate.stream) and each batch is published when the wall clock reaches
``t_batch_end / real_time_factor`` (absolute deadlines, so no drift); real_time_factor 0 publishes
as fast as the subscribers take the data (reliable keep-all publishers block on a full reader).
/clock carries the sim time of the last sample of each batch. RUN_INFO (latched) describes the
run at the start and again, with t_task_s and J_osc_m, at the end. ARM_MARKERS carries the
deformed arm (markers.py) at marker_rate_hz of sim time, each frame sent with the batch of its
sample; its critical points take the utilisation a FATIGUE message carries (<point>.utilisation).
"""

import sys
import time
from pathlib import Path

from flexrobot_common import cdr, ros_node, ros_params, topics
from flexrobot_common.ros_messages import message_class
from flexrobot_sim import streams
from flexrobot_sim.markers import MarkerSettings, MarkerStream, fatigue_utilisation
from flexrobot_sim.robot import load_robot
from flexrobot_sim.simulate import stream
from flexrobot_sim.urdf import export_urdf

SPIN_PERIOD_S = 0.05          # serve the node's own services (parameters) at least this often, wall s
# Simulated time per integration chunk. Long chunks keep the integrator and the DDS publishing
# apart (each runs hot in cache instead of interleaving): measured 22,300-26,800 samples/s end to
# end with 1 s against 15,600-23,400 with 0.1 s. At real time a chunk's first batch goes out late
# by the chunk's compute time (~30 ms).
CHUNK_S = 1.0
WAIT_SLICE_S = 0.1            # wait at most this long at a time, so that a stop is seen


class SimNode:
    def __init__(self, node, executor, stop):
        self.node = node
        self.executor = executor
        self.stop = stop
        self.log = node.get_logger()
        p = ros_params.param
        self.robot_file = p(node, "robot", "", "robot YAML file ('' = the shipped config/robot.yaml)")
        self.overrides = ros_params.string_array_param(node, "overrides", [], "robot overrides, KEY=VALUE")
        # (limits: ros_params.PARAM_LIMITS; a wrong type or value ends the node with one error line)
        self.rate_hz = p(node, "rate_hz", 1000.0, "output sample rate, Hz")
        self.rtf = p(node, "real_time_factor", 1.0, "sim seconds per wall second; 0 = as fast as possible",
                     note="0 = as fast as the subscribers take the data")
        self.cycles = p(node, "cycles", 1, "task cycles to run; 0 = loop forever", note="0 = loop forever")
        self.batch_size = p(node, "batch_size", streams.DEFAULT_BATCH, "samples per message")
        self.chunk_s = p(node, "chunk_s", CHUNK_S, "simulated time per integration chunk, s")
        self.wait, self.wait_timeout_s, self.ack_timeout_s = ros_params.delivery_params(node)
        # the deformed arm on ARM_MARKERS (markers.py), at a display rate of sim time
        self.marker_settings = MarkerSettings(
            rate_hz=float(p(node, "marker_rate_hz", 30.0, "arm markers per second of sim time; 0 = none",
                            minimum=0.0)),
            frame_id=p(node, "frame_id", "world", "frame_id of the arm markers"),
            exaggeration=float(p(node, "marker_exaggeration", MarkerSettings.exaggeration,
                                 "elastic deflection x this in the drawn links", above=0.0)))
        self.markers: MarkerStream | None = None
        # the critical points' colour: the utilisation <point>.utilisation on FATIGUE, once published
        node.create_subscription(message_class(topics.SIM_TOPICS[topics.STRESS]), topics.FATIGUE,
                                 self._on_fatigue, ros_node.output_qos(), raw=True)
        self.pubs = {}
        for topic, type_name in streams.published_topics().items():
            qos = ros_node.run_info_qos() if topic == topics.RUN_INFO else ros_node.stream_qos()
            self.pubs[topic] = node.create_publisher(message_class(type_name), topic, qos)
        # the URDF for RViz / Foxglove, latched for late joiners (not a stream: wait_acked needs not wait for it)
        self.description_pub = node.create_publisher(message_class("std_msgs/msg/String"), topics.ROBOT_DESCRIPTION,
                                                     ros_node.run_info_qos())
        self.published = 0
        self.sim_s = 0.0
        self.wall_s = 0.0

    def _publish(self, msg) -> None:
        pub = self.pubs[msg.topic]
        while True:
            try:
                pub.publish(msg.data)
                break
            except Exception as exc:  # noqa: BLE001 - a full, blocked writer times out: retry, never drop
                if self.stop.requested:
                    raise
                self.log.warning(f"publish on {msg.topic} failed ({exc}); retrying")
                time.sleep(0.01)
        self.published += 1

    def _on_fatigue(self, data) -> None:
        if self.markers is None:
            return
        try:
            traj = cdr.decode_trajectory(data)
        except ValueError:
            return                  # not ours to judge: the colours stay as they are
        if traj.positions.shape[0] == 0:
            return
        self.markers.set_utilisation(fatigue_utilisation(traj.joint_names, traj.positions[-1]))

    def run(self) -> None:
        robot = load_robot(self.robot_file or None, self.overrides)
        base_dir = Path(self.robot_file).resolve().parent if self.robot_file else None
        self.description_pub.publish(cdr.encode_string(export_urdf(robot, base_dir=base_dir)))
        ros_node.wait_for_subscribers(self.node, self.executor, self.pubs, self.wait, self.wait_timeout_s, self.stop)
        cycles = None if self.cycles == 0 else self.cycles
        enc = None
        wall0 = t0 = None
        first = last_chunk = None
        batch: list = []
        next_spin_s = 0.0
        for chunk in stream(robot, chunk_s=self.chunk_s, cycles=cycles, rate_hz=self.rate_hz):
            if enc is None:
                if self.marker_settings.rate_hz > 0:
                    self.markers = MarkerStream.for_run(chunk.robot_yaml, self.marker_settings)
                enc = streams.SimStreamEncoder.from_result(chunk, batch_size=self.batch_size, markers=self.markers)
                first = chunk
                for msg in enc.run_info_messages(chunk, final=False):
                    self._publish(msg)
                wall0, t0 = time.monotonic(), float(chunk.t_s[0])
                self.log.info(f"simulating {robot.name}: {len(chunk.stress_point_names)} stress points, "
                              f"{self.rate_hz:g} Hz, real-time factor {self.rtf:g}, "
                              f"{'endless' if cycles is None else cycles} cycle(s)")
            last_chunk = chunk
            for msg in enc.encode(chunk):
                batch.append(msg)
                if msg.topic == topics.CLOCK:       # a batch is complete: publish it at its sim time
                    self._send(batch, msg.log_time_ns / 1e9, wall0, t0)
                    batch = []
            if time.monotonic() >= next_spin_s:         # (a spin costs ~0.1 ms: not every chunk)
                self.executor.spin_once(timeout_sec=0)
                next_spin_s = time.monotonic() + SPIN_PERIOD_S
            if self.stop.requested:
                self.log.info(f"{self.stop.signal_name}: stopping the simulation")
                break
        if enc is None:
            return
        if not self.stop.requested:
            for msg in enc.encode(None, final=True):
                batch.append(msg)
            self._send(batch, enc.t_last_s, wall0, t0)
            t_task = getattr(last_chunk, "t_task_s", None)
            for msg in enc.run_info_messages(last_chunk if last_chunk is not None else first, final=True,
                                             t_task_s=enc.t_task_s if t_task is None else t_task):
                self._publish(msg)
        self.sim_s = (enc.t_last_s or 0.0) - t0
        self.wall_s = time.monotonic() - wall0
        rtf = self.sim_s / self.wall_s if self.wall_s > 0 else float("inf")
        self.log.info(f"simulated {self.sim_s:.3f} s in {self.wall_s:.3f} s wall (real-time factor {rtf:.2f}), "
                      f"{enc.samples_out} samples, {self.published} messages")

    def _send(self, batch, t_end_s, wall0, t0) -> None:
        """Publish a batch when the wall clock reaches its sim time (rtf > 0); not after a stop."""
        if self.rtf > 0:
            due = wall0 + (t_end_s - t0) / self.rtf
            while not self.stop.requested and (delay := due - time.monotonic()) > 0:
                self.executor.spin_once(timeout_sec=min(delay, WAIT_SLICE_S))     # (serves the services)
        if self.stop.requested:
            return
        for msg in batch:
            self._publish(msg)


def _serve(node, executor, stop) -> None:
    sim = SimNode(node, executor, stop)
    sim.run()
    ros_node.wait_acked(sim.pubs, sim.ack_timeout_s, log=sim.log, stop=stop)


def main(args=None):
    # ValueError/ArithmeticError/RuntimeError: e.g. the integrator diverged
    return ros_node.run_node("sim_node", _serve, args, failures=(ValueError, ArithmeticError, RuntimeError),
                           failure_prefix="simulation failed")


if __name__ == "__main__":
    sys.exit(main())
