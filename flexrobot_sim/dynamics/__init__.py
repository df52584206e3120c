"""The physics core: shape functions, cross-sections, links, the model (mass matrix and right-hand
side), kinematics, direct and recursive forward dynamics, stresses at the link roots, modes.
It imports nothing from ROS, MCAP, the command line or the review."""
