"""The run description on topics.RUN_INFO (std_msgs/String, JSON; README "Topics"): parsed and
checked once for every reader (the nodes, the MCAP reader's fallback for files without metadata)."""

import json

from . import topics


def parse_run_info(text: str) -> dict:
    """RUN_INFO JSON -> dict (ValueError when it is not a flexrobot run description)."""
    try:
        info = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"run info is not JSON: {exc}") from None
    if not isinstance(info, dict) or not isinstance(info.get(topics.META_POINTS), dict):
        raise ValueError("run info lacks the point materials")
    run_id = info.get("run_id", "")             # ("" in recordings made before run ids)
    if not isinstance(run_id, str):
        raise ValueError(f"run info has a run_id that is not a string: {run_id!r}")
    points = info.get("stress_points")
    if points is not None and (not isinstance(points, list) or not all(isinstance(x, str) for x in points)):
        raise ValueError("run info has stress_points that are not a list of names")
    info["run_id"] = run_id
    return info
