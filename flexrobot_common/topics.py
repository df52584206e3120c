"""The topic contract shared by the sim node, the recorder, the player, the fatigue node,
the lifetime monitor, `flexrobot simulate -o` and the MCAP replay (README, "Topics").

Batched numeric streams are ``trajectory_msgs/JointTrajectory``: ``joint_names`` name the
channels, ``header.stamp`` is the sim time of the first sample and each point's
``time_from_start`` is the offset of its sample, so t_i = stamp + time_from_start (ns exact).
This module is ROS-free: names and channel helpers only.
"""

CLOCK = "/clock"                                  # rosgraph_msgs/Clock
JOINT_STATES = "/joint_states"                    # sensor_msgs/JointState, link side, latest sample
MOTOR_STATES = "/flexrobot/motor_states"          # sensor_msgs/JointState, motor side, latest sample
LINK_JOINTS = "/flexrobot/link_joints"            # JointTrajectory: q_A, dq_A, effort = gear torque
MOTOR_JOINTS = "/flexrobot/motor_joints"          # JointTrajectory: q_M, dq_M, effort = motor torque
DESIRED_JOINTS = "/flexrobot/desired_joints"      # JointTrajectory: q_d, dq_d, accelerations = ddq_d
ELASTIC = "/flexrobot/elastic"                    # JointTrajectory: q_e, dq_e, names link<i>.<v|w|theta><k>
END_EFFECTOR = "/flexrobot/end_effector"          # JointTrajectory: EE_CHANNELS, m
SECTION_LOADS = "/flexrobot/section_loads"        # JointTrajectory: <station>.<N|Qy|Qz|Mx|My|Mz>, N and N m
STRESS = "/flexrobot/stress"                      # JointTrajectory: <point>.sigma, <point>.tau, Pa
TASK_CYCLE = "/flexrobot/task_cycle"              # std_msgs/Header: stamp = end of cycle, frame_id = cycle index
DIAGNOSTICS = "/diagnostics"                      # diagnostic_msgs/DiagnosticArray
FATIGUE = "/flexrobot/fatigue"                    # JointTrajectory, one point: <point>.damage, ...
LIFETIME = "/flexrobot/lifetime"                  # JointTrajectory, one point: LIFETIME_CHANNELS
ARM_MARKERS = "/flexrobot/arm_markers"            # visualization_msgs/MarkerArray: the deformed arm (markers.py)
RUN_INFO = "/flexrobot/run_info"                  # std_msgs/String, transient local: JSON {META_RUN: {...},
#   META_POINTS: {point: material}, "stress_points": [...], "final": bool}; sent at the start (without
#   t_task_s, J_osc_m) and again at the end of a finite run; the recorder turns it into the metadata records
ROBOT_DESCRIPTION = "/robot_description"          # std_msgs/String, transient local: the robot's URDF (ROS's name,
#   read by RViz and Foxglove), flexrobot_sim.urdf.export_urdf; sent once at the start

EE_CHANNELS = (
    "desired.x", "desired.y", "desired.z",
    "actual.x", "actual.y", "actual.z",
    "error.x", "error.y", "error.z", "error.norm",
)
FATIGUE_SUFFIXES = ("damage", "critical_angle_rad", "lifetime_s", "t_task_s", "cycles", "utilisation")
LIFETIME_CHANNELS = ("consumed_fraction", "remaining_life_s", "service_time_s", "damage_max")

# Every topic sim_node publishes, with its ROS type: what the recorder records by default.
SIM_TOPICS = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    JOINT_STATES: "sensor_msgs/msg/JointState",
    MOTOR_STATES: "sensor_msgs/msg/JointState",
    LINK_JOINTS: "trajectory_msgs/msg/JointTrajectory",
    MOTOR_JOINTS: "trajectory_msgs/msg/JointTrajectory",
    DESIRED_JOINTS: "trajectory_msgs/msg/JointTrajectory",
    ELASTIC: "trajectory_msgs/msg/JointTrajectory",
    END_EFFECTOR: "trajectory_msgs/msg/JointTrajectory",
    SECTION_LOADS: "trajectory_msgs/msg/JointTrajectory",
    STRESS: "trajectory_msgs/msg/JointTrajectory",
    TASK_CYCLE: "std_msgs/msg/Header",
    ARM_MARKERS: "visualization_msgs/msg/MarkerArray",      # at marker_rate_hz of sim time; none at 0
}

# MCAP metadata records written beside the topics (name -> string map).
META_RUN = "flexrobot.run"            # keys: robot_yaml, t_task_s, mass_kg, J_osc_m, version
META_POINTS = "flexrobot.points"      # keys: <point> -> material name


def stress_channels(point_names):
    """Channel names of the stress stream for the given critical points, in order."""
    return [f"{p}.{c}" for p in point_names for c in ("sigma", "tau")]


def split_stress_channels(channel_names):
    """Point names and the (sigma, tau) channel indices of each, from a stress stream's names.

    Raises ValueError naming the offending channel when a name is not <point>.sigma or
    <point>.tau, or a point lacks one of the pair.
    """
    sigma_idx, tau_idx = {}, {}
    for i, name in enumerate(channel_names):
        point, _, kind = name.rpartition(".")
        if not point or kind not in ("sigma", "tau"):
            raise ValueError(f"unknown stress channel {name!r} (expected <point>.sigma or <point>.tau)")
        (sigma_idx if kind == "sigma" else tau_idx)[point] = i
    points = list(dict.fromkeys(n.rpartition(".")[0] for n in channel_names))
    for p in points:
        if p not in sigma_idx or p not in tau_idx:
            raise ValueError(f"stress point {p!r} lacks its {'tau' if p in sigma_idx else 'sigma'} channel")
    return points, [sigma_idx[p] for p in points], [tau_idx[p] for p in points]
