"""Numbers as people read them in the commands' text output (files and JSON keep full SI values)."""

import math


def seconds_text(t_s: float) -> str:
    """A duration in seconds the same way in every command (`simulate`, `fatigue`): 4 significant
    digits, so one run's t_task reads identically wherever it is printed."""
    t = float(t_s)
    if not math.isfinite(t):
        return "infinite" if t > 0 else str(t)
    return f"{t:.4g}"
