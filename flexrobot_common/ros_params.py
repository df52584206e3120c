"""Node parameters: declared with a default and a description and checked before use, so a
node never starts with a value its code would misread (PARAM_LIMITS, one meaning per name in
all nodes); a wrong type or value is a UserError naming the parameter, never rclpy's
InvalidParameterTypeException."""

import math

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.parameter import Parameter

from .errors import UserError

# The allowed values of every node parameter that has a limit, by name (one meaning per name in
# all nodes): ("min", x) value >= x, ("above", x) value > x, ("choices", (...)). param() checks
# them (keyword arguments of param() take precedence), so a node cannot start with a value its
# code would misread. Floats must also be finite.
PARAM_LIMITS = {
    # sim_node
    "rate_hz": ("above", 0.0), "real_time_factor": ("min", 0.0), "cycles": ("min", 0),
    "batch_size": ("min", 1), "chunk_s": ("above", 0.0),
    # publishing nodes (delivery_params)
    "wait_timeout_s": ("min", 0.0), "ack_timeout_s": ("min", 0.0),
    # recorder_node
    "chunk_size": ("min", 1), "flush_interval_s": ("min", 0.0),
    # player_node
    "rate": ("min", 0.0), "clock_period_s": ("above", 0.0),
    # fatigue_node, lifetime_monitor
    "publish_rate_hz": ("min", 0.0), "warn_consumed": ("min", 0.0), "error_consumed": ("above", 0.0),
    "design_life_s": ("min", 0.0), "run_info_timeout_s": ("min", 0.0), "feed_block_samples": ("min", 1),
    "max_update_s": ("above", 0.0),
}   # (names checked where they are used: log_time in recorder_node, compression in mcap_writer.Ros2McapWriter,
    # haigh/miner/material in checked_analysis)

_KINDS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _kind(value) -> str:
    return _KINDS.get(type(value), type(value).__name__)


def _limit_text(limit) -> str:
    if limit is None:
        return ""
    how, x = limit
    if how == "choices":
        return f" ({' or '.join(repr(c) for c in x)})"
    return f" {'>=' if how == 'min' else '>'} {x:g}"


def checked_param_value(node_name: str, name: str, value, default, limit=None, note: str = ""):
    """A parameter value checked against the type of its default and its limit (see
    PARAM_LIMITS); an integer is accepted for a float parameter. UserError naming the parameter,
    the value and what is allowed otherwise."""
    want = type(default)
    if want is float and type(value) is int:
        value = float(value)
    allowed = f"{_KINDS.get(want, want.__name__)}{_limit_text(limit)}{f' ({note})' if note else ''}"
    ok = type(value) is want
    if ok and want is float and not math.isfinite(value):
        ok = False
    if ok and limit is not None:
        how, x = limit
        ok = value in x if how == "choices" else (value >= x if how == "min" else value > x)
    if not ok:
        what = "is out of range" if type(value) is want else f"({_kind(value)}) has the wrong type"
        raise UserError(f"{node_name} parameter {name} = {value!r} {what}: must be {allowed}")
    return value


def _override(node, name: str):
    """The value given for `name` on the command line or in a --params-file, or None."""
    given = getattr(node, "_parameter_overrides", {}).get(name)    # (rclpy keeps no public accessor)
    return None if given is None else given.value


def param(node, name: str, default, description: str = "", *, minimum=None, above=None, choices=None,
          note: str = ""):
    """Declare a parameter with a default and a description, return its value, checked
    (checked_param_value) against minimum / above / choices if given, else PARAM_LIMITS[name]:
    a wrong type (e.g. cycles:=abc) or a value out of range is a UserError, never rclpy's
    InvalidParameterTypeException."""
    if minimum is not None:
        limit = ("min", minimum)
    elif above is not None:
        limit = ("above", above)
    elif choices is not None:
        limit = ("choices", tuple(choices))
    else:
        limit = PARAM_LIMITS.get(name)
    given = _override(node, name)
    value = default if given is None else given
    value = checked_param_value(node.get_name(), name, value, default, limit, note)
    try:
        return node.declare_parameter(name, value, ParameterDescriptor(description=description),
                                      ignore_override=True).value
    except InvalidParameterTypeException as exc:
        raise UserError(f"{node.get_name()} parameter {name}: {exc}") from None


def _array_param(node, name: str, ptype, convert, what: str, description: str):
    """An array parameter of type ptype declared without a default (value [] unless set); the
    given value converted item by item (convert), UserError naming a wrong one."""
    given = _override(node, name)
    desc = ParameterDescriptor(description=description)
    if given is None:
        return list(node.declare_parameter(name, ptype, desc).value or [])
    items = given if isinstance(given, (list, tuple)) or hasattr(given, "tolist") else None
    try:
        if items is None:
            raise TypeError
        values = [convert(v) for v in list(items)]
    except (TypeError, ValueError):
        raise UserError(f"{node.get_name()} parameter {name} = {given!r} has the wrong type: must be {what}") from None
    try:
        declared = node.declare_parameter(name, values if values else ptype, desc, ignore_override=True)
        return list(declared.value or [])
    except InvalidParameterTypeException as exc:
        raise UserError(f"{node.get_name()} parameter {name}: {exc}") from None


def _as_str(v) -> str:
    if not isinstance(v, str):
        raise TypeError
    return v


def _as_float(v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise TypeError
    return float(v)


def string_array_param(node, name: str, default: list[str], description: str = "") -> list[str]:
    """A string-array parameter; an empty default declares the type only (value [] unless set).
    Empty strings are dropped, so YAML files can write [""] for "none" (rcl cannot type [])."""
    if default and _override(node, name) is None:
        value = node.declare_parameter(name, [str(v) for v in default],
                                       ParameterDescriptor(description=description)).value
    else:
        value = _array_param(node, name, Parameter.Type.STRING_ARRAY, _as_str, "a list of strings", description)
    return [str(v) for v in (value or []) if str(v) != ""]


def double_array_param(node, name: str, description: str = "") -> list[float]:
    """A list-of-numbers parameter (integers accepted), [] unless set; finite values only."""
    return [float(v) for v in _array_param(node, name, Parameter.Type.DOUBLE_ARRAY, _as_float,
                                           "a list of finite numbers", description)]


def parse_wait_spec(entries) -> dict[str, int]:
    """'topic=count' entries -> {topic: count}; ValueError naming a bad entry."""
    out = {}
    for e in entries:
        topic, sep, count = str(e).rpartition("=")
        if not sep or not topic or not count.strip().isdigit():
            raise ValueError(f"bad entry {e!r} (expected '<topic>=<count>')")
        out[topic.strip()] = int(count)
    return out


def delivery_params(node) -> tuple[dict[str, int], float, float]:
    """The publishing nodes' start/end parameters: (wait_for_subscribers as {topic: count},
    wait_timeout_s, ack_timeout_s)."""
    entries = string_array_param(node, "wait_for_subscribers", [],
                                 "start when these topics have subscribers: '<topic>=<count>'")
    try:
        wait = parse_wait_spec(entries)
    except ValueError as exc:
        raise UserError(f"{node.get_name()} parameter wait_for_subscribers: {exc}") from None
    wait_timeout_s = float(param(node, "wait_timeout_s", 30.0, "give up waiting for subscribers after, s"))
    ack_timeout_s = float(param(node, "ack_timeout_s", 30.0, "at the end, wait this long for acknowledgements"))
    return wait, wait_timeout_s, ack_timeout_s
