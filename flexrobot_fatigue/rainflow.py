"""Rainflow cycle counting per ASTM E1049-85 (rainflow counting, section 5.4), with exact cycle values.

The history is first reduced to its reversals (peaks and valleys, plateaus collapsed, first and
last sample kept), then counted with the three-point rule of the standard: with Y the range of the two
older and X the range of the two newest points on the stack, X >= Y counts Y, as a half cycle
when Y holds the starting point (which is then discarded), else as a full cycle (both its points
discarded). What remains on the stack at the end (the residue) is counted as half cycles.

Cycles come out in the order they are counted, as (range, mean, count) with
range = |x1 - x2|, mean = (x1 + x2)/2 and count 1.0 or 0.5: the same values, bit for bit and in the
same order, as `rainflow.extract_cycles` (PyPI `rainflow` 3.2.0) for any series of three or more
samples that is not constant (the package counts nothing for two samples and a zero-range half
cycle for a constant series). Damage uses these exact values; `rainflow_matrix` bins them for
display only.

Edge cases: fewer than two distinct values (empty, one sample, constant) give no cycles; a
monotonic series (or two different samples) gives one half cycle of its full range.

A periodic history (one period repeated forever) leaves no residue: periodic.py counts the period
rotated to start at its maximum and closed by it, the standard's treatment of a repeated block.
"""

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class Cycles:
    """Rainflow cycles, exact and unbinned, in counting order (ASTM E1049-85 rainflow counting)."""

    range: np.ndarray   # (n,) |x1 - x2|, the stress range (twice the amplitude)
    mean: np.ndarray    # (n,) (x1 + x2) / 2
    count: np.ndarray   # (n,) 1.0 for a full cycle, 0.5 for a half cycle
    start: np.ndarray   # (n,) value at which the cycle starts
    end: np.ndarray     # (n,) value at which it ends (its first reversal)

    @property
    def amplitude(self) -> np.ndarray:
        return 0.5 * self.range

    @property
    def total(self) -> float:
        """Number of cycles, half cycles counting 0.5."""
        return float(self.count.sum())

    def __len__(self) -> int:
        return int(self.count.shape[0])


@dataclass(frozen=True)
class RainflowMatrix:
    """Binned rainflow matrix for display: counts[i, j] cycles with mean in bin i, amplitude in bin j."""

    counts: np.ndarray        # (n_mean, n_amplitude)
    mean_edges: np.ndarray    # (n_mean + 1,)
    amplitude_edges: np.ndarray  # (n_amplitude + 1,)


@njit(cache=True, error_model="numpy")
def _reversal_indices(x):
    """Indices of the reversals of x: the first sample, every sample after which the series turns
    (the last sample of a plateau), the last sample. Branch-free compaction: the direction changes
    at random in noisy histories, which a branch would mispredict. Empty when x has fewer than two
    distinct values."""
    n = x.shape[0]
    out = np.empty(n, dtype=np.int64)
    i = 1
    while i < n and x[i] == x[0]:
        i += 1
    if i >= n:
        return out[:0]
    out[0] = 0
    m = 1
    prev = x[i - 1]
    dprev = (x[i] > prev) * 1.0 - (x[i] < prev) * 1.0
    for j in range(i, n):
        xj = x[j]
        sgn = (xj > prev) * 1.0 - (xj < prev) * 1.0
        out[m] = j - 1
        m += sgn * dprev < 0.0          # the run turned: sample j - 1 was a reversal
        dprev = sgn if sgn != 0.0 else dprev
        prev = xj
    out[m] = n - 1
    return out[: m + 1]


@njit(cache=True, error_model="numpy")
def _count_reversals(r):
    """ASTM E1049-85 three-point rainflow counting of a reversal sequence r (alternating peaks and
    valleys). Returns (start, end, count) of the cycles in counting order, the residue last.

    With X = |new - top| and Y the range of the top two stack points, X >= Y counts Y: a half cycle
    when Y holds the starting point (which is discarded), else a full cycle (both discarded).
    """
    n = r.shape[0]
    cap = max(n - 1, 0)
    c_from = np.empty(cap)
    c_to = np.empty(cap)
    c_cnt = np.empty(cap)
    st = np.empty(max(n, 1))
    rg = np.empty(max(n, 1))           # rg[j] = |st[j] - st[j - 1]|
    m = 0
    ns = 0
    for i in range(n):
        v = r[i]
        if ns == 0:
            st[0] = v
            ns = 1
            continue
        X = abs(v - st[ns - 1])
        while ns >= 2 and X >= rg[ns - 1]:
            c_from[m] = st[ns - 2]
            c_to[m] = st[ns - 1]
            if ns == 2:
                c_cnt[m] = 0.5          # Y holds the starting point: discard it
                st[0] = st[1]
                ns = 1
            else:
                c_cnt[m] = 1.0
                ns -= 2
            m += 1
            X = abs(v - st[ns - 1])
        st[ns] = v
        rg[ns] = X
        ns += 1
    for j in range(ns - 1):
        c_from[m] = st[j]
        c_to[m] = st[j + 1]
        c_cnt[m] = 0.5
        m += 1
    return c_from[:m], c_to[:m], c_cnt[:m]


def _as_series(x) -> np.ndarray:
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"rainflow needs a 1-D series, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("rainflow series contains NaN or inf")
    return a


def reversals(x) -> tuple[np.ndarray, np.ndarray]:
    """(indices, values) of the reversals of x (ASTM E1049-85 peak-valley reduction)."""
    a = _as_series(x)
    idx = _reversal_indices(a)
    return idx, a[idx]


def count_reversals(reversal_values) -> Cycles:
    """Rainflow cycles of a sequence that already alternates peak/valley (ASTM E1049-85 rainflow counting)."""
    r = _as_series(reversal_values)
    c_from, c_to, c_cnt = _count_reversals(r)
    return Cycles(range=np.abs(c_from - c_to), mean=0.5 * (c_from + c_to), count=c_cnt,
                  start=c_from, end=c_to)


def extract_cycles(x) -> Cycles:
    """Rainflow cycles of the history x: reversals, three-point counting, residue as half cycles."""
    a = _as_series(x)
    return count_reversals(a[_reversal_indices(a)])


def rainflow_matrix(cycles: Cycles, n_mean: int = 32, n_amplitude: int = 32,
                    mean_range=None, amplitude_range=None) -> RainflowMatrix:
    """Bin cycles into a mean x amplitude matrix of counts (display only; damage uses exact values)."""
    amp = cycles.amplitude
    if mean_range is None:
        lo, hi = (float(cycles.mean.min()), float(cycles.mean.max())) if len(cycles) else (0.0, 0.0)
        mean_range = (lo, hi) if hi > lo else (lo - 0.5, lo + 0.5)
    if amplitude_range is None:
        hi = float(amp.max()) if len(cycles) else 0.0
        amplitude_range = (0.0, hi if hi > 0 else 1.0)
    counts, mean_edges, amp_edges = np.histogram2d(
        cycles.mean, amp, bins=(n_mean, n_amplitude), range=(mean_range, amplitude_range),
        weights=cycles.count)
    return RainflowMatrix(counts=counts, mean_edges=mean_edges, amplitude_edges=amp_edges)
