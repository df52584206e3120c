"""flexrobot_sim: elastic multi-link robot model (direct Ritz approach), load-case simulation,
design study, ROS nodes and the `flexrobot` command."""
