"""Shared fixtures: an isolated DDS environment per ROS test, and the venv's executables."""

import itertools
import os
import sys
from pathlib import Path

import pytest

VENV_BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parent.parent
_domain_ids = itertools.count()


def _next_domain_id() -> int:
    # Spread by pid so concurrent pytest sessions on one machine rarely share a domain.
    return 1 + (os.getpid() * 7 + next(_domain_ids)) % 100


@pytest.fixture
def ros_env():
    """Environment for ROS subprocesses: own ROS_DOMAIN_ID, discovery on localhost only."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(_next_domain_id())
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    env["PYTHONUNBUFFERED"] = "1"
    return env
