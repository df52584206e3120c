"""x-y plots inside a rerun 2D view: rerun has no scatter/xy view with axes, so draw them.

`Axes2D` maps data coordinates (x right, y up) onto a canvas in rerun's 2D space (y down) and
logs the frame, tick marks, tick labels and axis titles as static 2D primitives. Everything a
figure plots goes through `Axes2D.xy` so it lands on the same scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rerun as rr
from matplotlib.ticker import MaxNLocator

AXIS_COLOR = (170, 170, 170)
TEXT_COLOR = (220, 220, 220)


def padded_range(values, *, pad: float = 0.05, include_zero: bool = False) -> tuple[float, float]:
    """A plotting range around the finite values, widened by `pad` of its span (a unit span when flat)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if include_zero:
        v = np.append(v, 0.0)
    if v.size == 0:
        return 0.0, 1.0
    lo, hi = float(v.min()), float(v.max())
    span = hi - lo
    if span == 0.0:
        span = abs(hi) if hi != 0.0 else 1.0
    return lo - pad * span, hi + pad * span


@dataclass(frozen=True)
class Axes2D:
    """A data window [x_range] x [y_range] drawn on a width x height canvas with a margin."""

    x_range: tuple[float, float]
    y_range: tuple[float, float]
    width: float = 900.0
    height: float = 560.0
    margin: float = 80.0

    def xy(self, x, y) -> np.ndarray:
        """(n, 2) canvas positions of data points (rerun 2D: y grows downwards)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        (x0, x1), (y0, y1) = self.x_range, self.y_range
        u = self.margin + (x - x0) / (x1 - x0) * (self.width - 2 * self.margin)
        v = self.height - self.margin - (y - y0) / (y1 - y0) * (self.height - 2 * self.margin)
        return np.column_stack([u.ravel(), v.ravel()])

    def scale(self) -> tuple[float, float]:
        """Canvas units per data unit along x and y (both positive)."""
        (x0, x1), (y0, y1) = self.x_range, self.y_range
        return (self.width - 2 * self.margin) / (x1 - x0), (self.height - 2 * self.margin) / (y1 - y0)

    def log(self, rec: rr.RecordingStream, path: str, *, x_label: str, y_label: str,
            title: str = "", n_ticks: int = 6, x_ticks=None, y_ticks=None, x_tick_labels=None,
            y_tick_labels=None) -> None:
        """Log the frame, ticks and labels of these axes under `path`/axes (static).

        Ticks default to matplotlib's MaxNLocator; explicit ticks may carry their own labels."""
        (x0, x1), (y0, y1) = self.x_range, self.y_range
        xt = np.asarray(x_ticks if x_ticks is not None else MaxNLocator(n_ticks).tick_values(x0, x1), float)
        yt = np.asarray(y_ticks if y_ticks is not None else MaxNLocator(n_ticks).tick_values(y0, y1), float)
        xl = list(x_tick_labels) if x_tick_labels is not None else [_fmt(v) for v in xt]
        yl = list(y_tick_labels) if y_tick_labels is not None else [_fmt(v) for v in yt]
        keep_x = (xt >= x0) & (xt <= x1)
        keep_y = (yt >= y0) & (yt <= y1)
        xt, xl = xt[keep_x], [t for t, k in zip(xl, keep_x, strict=True) if k]
        yt, yl = yt[keep_y], [t for t, k in zip(yl, keep_y, strict=True) if k]
        corners = self.xy([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0])
        tick = 0.012 * min(self.width, self.height)
        bx = self.xy(xt, np.full_like(xt, y0))
        ly = self.xy(np.full_like(yt, x0), yt)
        strips = [corners]
        strips += [np.array([p, p + (0.0, tick)]) for p in bx]
        strips += [np.array([p, p - (tick, 0.0)]) for p in ly]
        rec.log(f"{path}/axes/frame", rr.LineStrips2D(strips, colors=AXIS_COLOR, radii=0.8, draw_order=1.0),
                static=True)
        labels = xl + yl
        positions = np.vstack([bx + (0.0, 3.0 * tick), ly - (3.5 * tick, 0.0)]) if labels else np.empty((0, 2))
        rec.log(f"{path}/axes/tick_labels",
                rr.Points2D(positions, labels=labels, radii=0.5, colors=TEXT_COLOR, show_labels=True),
                static=True)
        # x title under the tick labels; y title above the y axis (no rotated text in rerun)
        title_pos = [[self.width / 2, self.height - 0.25 * self.margin],
                     [self.margin + 3.5 * len(y_label), 0.62 * self.margin]]
        texts = [x_label, y_label]
        if title:
            title_pos.append([self.width / 2, 0.22 * self.margin])
            texts.append(title)
        rec.log(f"{path}/axes/titles", rr.Points2D(title_pos, labels=texts, radii=0.5, colors=TEXT_COLOR,
                                                  show_labels=True), static=True)

    def bounds(self) -> tuple[list[float], list[float]]:
        """(x_range, y_range) of the whole canvas, for a 2D view's visual bounds."""
        return [0.0, self.width], [0.0, self.height]


def _fmt(v: float) -> str:
    return f"{v:.4g}" if v != 0 else "0"
