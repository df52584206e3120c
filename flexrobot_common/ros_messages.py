"""ROS message classes by type name, for the nodes that publish or subscribe to types they learn
at run time (sim_node from the topic contract, recorder_node and player_node from the graph or
a file)."""

import importlib


def message_class(type_name: str):
    """The rclpy message class of 'pkg/msg/Type'."""
    pkg, ns, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)
