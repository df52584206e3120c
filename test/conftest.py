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
def ros_env(tmp_path):
    """Environment for ROS subprocesses: own ROS_DOMAIN_ID, discovery on localhost only, and the
    per-user data directory (node outputs with no path given) inside the test's tmp_path."""
    env = dict(os.environ)
    env["FLEXROBOT_DATA_DIR"] = str(tmp_path / "data")
    env["ROS_DOMAIN_ID"] = str(_next_domain_id())
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    env["PYTHONUNBUFFERED"] = "1"
    return env
