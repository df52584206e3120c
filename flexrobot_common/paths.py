"""Where the package's shipped files live, in a source checkout, a venv or a colcon install."""

import os
import sys
import time
from pathlib import Path

PACKAGE = "flexrobot"
_SOURCE_CONFIG = Path(__file__).resolve().parent.parent / "config"


def ensure_ament_prefix() -> None:
    """Make `ament_index_python.get_package_share_directory('flexrobot')` work inside a venv.

    The ROS wheels install share/ into sys.prefix but leave AMENT_PREFIX_PATH unset, so the
    index lookup finds nothing; append sys.prefix when it holds our package marker.
    """
    marker = Path(sys.prefix) / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if marker.exists() and sys.prefix not in prefixes:
        os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([*prefixes, sys.prefix])


def share_directory() -> Path | None:
    """share/flexrobot of the installed package, or None when it is not installed."""
    ensure_ament_prefix()
    try:                           # why: ament_index_python comes with ROS, which a plain install may lack
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        return None
    try:
        return Path(get_package_share_directory(PACKAGE))
    except PackageNotFoundError:
        return None


def config_file(name: str) -> Path:
    """A shipped config file: the source tree's config/ first (editable installs stay current),
    else share/flexrobot/config of the install."""
    source = _SOURCE_CONFIG / name
    if source.exists():
        return source
    share = share_directory()
    if share is not None and (share / "config" / name).exists():
        return share / "config" / name
    return source


def user_data_dir() -> Path:
    """Where node outputs go when no path is given: $FLEXROBOT_DATA_DIR, else
    $XDG_DATA_HOME/flexrobot, else ~/.local/share/flexrobot (XDG Base Directory spec); created
    on first use. Never the current directory, so a launch cannot litter or silently reuse it."""
    env = os.environ.get("FLEXROBOT_DATA_DIR")
    if env:
        base = Path(env)
    else:
        xdg = os.environ.get("XDG_DATA_HOME")
        base = (Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".local" / "share") / PACKAGE
    base.mkdir(parents=True, exist_ok=True)
    return base


def default_recording() -> Path:
    """Where a recording goes when no output is given (recorder_node, `flexrobot launch --record`):
    flexrobot_<date>_<time>.mcap in the per-user data directory (user_data_dir), never the
    current directory."""
    return user_data_dir() / time.strftime("flexrobot_%Y%m%d_%H%M%S.mcap")
