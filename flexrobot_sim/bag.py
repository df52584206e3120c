"""The run file of a simulation: `flexrobot simulate -o` and the design study write a SimResult as
the MCAP the sim node + recorder node produce (the same topics, types and message bytes, from
streams.py), with the project's one MCAP writer (flexrobot_common.mcap_writer)."""

from flexrobot_common import cdr, topics
from flexrobot_common.errors import UserError
from flexrobot_common.mcap_writer import SIM_PUBLISHER_QOS, Ros2McapWriter
from flexrobot_common.output_file import atomic_output
from flexrobot_sim import streams
from flexrobot_sim.markers import MarkerSettings, MarkerStream
from flexrobot_sim.urdf import run_urdf

DEFAULT_MARKERS = MarkerSettings()          # sim_node's defaults
# topics.ROBOT_DESCRIPTION as sim_node offers it (latched) and a recorder records it: transient
# local, so rosbag2 replay and Foxglove latch the one message
LATCHED_QOS = {**SIM_PUBLISHER_QOS, "durability": "transient_local"}


def write_run_mcap(path, result, *, batch_size: int | None = None,
                   markers: MarkerSettings | None = DEFAULT_MARKERS) -> None:
    """Write a SimResult as the MCAP the sim node + recorder node produce: the topics of
    topics.SIM_TOPICS with the same types and message bytes (streams.py), log time = sim time
    of each message, and the run metadata records topics.META_RUN / topics.META_POINTS.
    batch_size: samples per message (default streams.DEFAULT_BATCH, the sim node's default).
    markers: the display frames on topics.ARM_MARKERS (default: sim_node's defaults; None or
    rate_hz 0: none), drawn from the result's robot description (none for a result without one).
    One topics.ROBOT_DESCRIPTION message (the URDF, urdf.run_urdf) at the first sample's time,
    transient local in the offered QoS (none for a result without a robot description).
    Written to .NAME.PID.part and renamed (output_file.atomic_output); a failing write is an
    OutputError naming `path`, with nothing left under it."""
    frames = None
    if markers is not None and markers.rate_hz > 0:
        try:
            frames = MarkerStream.for_run(result.robot_yaml, markers)
        except UserError:       # (a hand-made result with no real robot description: nothing to draw)
            frames = None
    try:
        urdf = run_urdf(result.robot_yaml)
    except UserError:           # (as for the markers)
        urdf = None
    enc = streams.SimStreamEncoder.from_result(result, batch_size=batch_size or streams.DEFAULT_BATCH,
                                               markers=frames)
    with atomic_output(path) as tmp, Ros2McapWriter(tmp) as bag:     # a full disk leaves no torn run
        for topic, type_name in streams.published_topics().items():
            bag.add_topic(topic, type_name, streams.publisher_qos_dict(topic))
        if urdf is not None:
            bag.add_topic(topics.ROBOT_DESCRIPTION, "std_msgs/msg/String", LATCHED_QOS)
            bag.write(topics.ROBOT_DESCRIPTION, cdr.encode_string(urdf), int(streams.to_ns(result.t_s[0])))
        for msg in enc.run_info_messages(result, final=False):
            bag.write(msg.topic, msg.data, msg.log_time_ns)
        for msg in enc.encode(result, final=True):
            bag.write(msg.topic, msg.data, msg.log_time_ns)
        for msg in enc.run_info_messages(result, final=True, t_task_s=result.t_task_s, J_osc_m=result.J_osc_m,
                                         criteria=getattr(result, "criteria", None)):
            bag.write(msg.topic, msg.data, msg.log_time_ns)
        for name, data in streams.run_metadata(result).items():
            bag.add_metadata(name, data)
