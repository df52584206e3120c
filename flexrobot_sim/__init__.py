"""flexrobot_sim: elastic multi-link robot model (direct Ritz approach), load-case simulation,
design study, ROS nodes and the `flexrobot` command."""

import flexrobot_fatigue  # noqa: F401  (sets AMENT_PREFIX_PATH for the venv install)
