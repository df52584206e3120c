"""Damage per cycle of a periodic stress history: the steady state of repeating one period.

A load case that repeats its cycle forever has, on every cutting plane, the rainflow count of
one period closed on itself (ASTM E1049-85, the treatment of a repeated block): the period is
rotated to start at the global maximum of tau_phi and closed by that maximum, so every reversal
pairs into a full cycle and no residue is left (the largest range closes last, as two halves of
one full cycle). D_cycle(phi) = sum n_i / N_i over that count (eq. 6/8), D_max = max_phi,
t_life = t_cycle / D_max (eq. 5). The result does not depend on how many cycles were simulated
once the start transient has died away, unlike a whole-history count in which the residue's
half cycles and the start from rest are part of the count.

The kernel (accumulator._periodic_planes, next to the counting step it reuses, so numba's cache
of both is invalidated together) fuses eq. 7, reversal detection on the rotated period and the
accumulator's counting step (_push: Tresca, Haigh, Woehler, Miner) per plane, so no (planes x
samples) array is formed; it needs the period's samples (one cycle) in memory.
"""

import math

import numpy as np

from flexrobot_common.errors import UserError

from .accumulator import _periodic_planes, _series
from .cutting_plane import as_angles_deg, plane_coefficients
from .haigh import haigh_code
from .lifetime import PointLifetime, summarise
from .material import Material
from .woehler import miner_code

MIN_PERIOD_SAMPLES = 3      # a period needs a start, a turn and an end to hold a cycle
MAX_HELD_SAMPLES = 2_000_000   # the live estimate holds one cycle; a stream without cycle ends must not grow


def analyse_period(sigma_pa, tau_pa, material: Material, *, t_cycle_s: float, name: str = "point",
                   angles_deg=None, haigh: str = "fkm", miner: str = "original") -> PointLifetime:
    """Algorithm 2 on one period repeated forever: damage per cycle per plane, D_max, critical
    angle and t_life = t_cycle / D_max. sigma_pa, tau_pa: (n,) the period's samples [Pa], n >= 3,
    without repeating the first sample at the end (repeating it changes nothing); t_cycle_s: the
    period [s]. PointLifetime.t_task_s is t_cycle_s and .damage the damage per cycle."""
    if not isinstance(material, Material):
        raise UserError(f"material must be a Material, got {type(material).__name__}")
    sigma = _series(sigma_pa, "sigma")
    tau = _series(tau_pa, "tau")
    if sigma.shape != tau.shape:
        raise UserError(f"sigma and tau differ in length ({sigma.size}, {tau.size})")
    if sigma.shape[0] < MIN_PERIOD_SAMPLES:
        raise UserError(f"a period needs at least {MIN_PERIOD_SAMPLES} samples, got {sigma.shape[0]}")
    if not (math.isfinite(t_cycle_s) and t_cycle_s > 0):
        raise UserError(f"the period t_cycle = {t_cycle_s!r} s must be positive")
    angles = as_angles_deg(angles_deg).copy()
    a, b = plane_coefficients(angles)
    m = material
    D, C, U = _periodic_planes(sigma, tau, a, b, float(m.sigma_W_pa), float(m.M_sigma), float(m.R_m_pa),
                               float(m.k), float(m.N_D), haigh_code(haigh), miner_code(miner))
    return summarise(name, angles, D, C, U, t_cycle_s, material=m.name, haigh=haigh, miner=miner)


def _half_step_s(t_s: np.ndarray) -> float:
    return 0.5 * float(np.median(np.diff(t_s))) if t_s.size > 1 else 0.0


def last_cycle(t_s, cycle_end_s) -> tuple[np.ndarray, float]:
    """(sample indices, t_cycle_s) of the last complete task cycle of a run sampled at t_s, whose
    cycles end at cycle_end_s (the /flexrobot/task_cycle stamps): the samples in
    (previous end, last end], the first cycle from the first sample. UserError when no cycle end
    lies within the samples."""
    windows = cycle_windows(t_s, cycle_end_s)
    if not windows:
        raise UserError("the run has no complete task cycle within its samples")
    return windows[-1]


def cycle_windows(t_s, cycle_end_s) -> list[tuple[np.ndarray, float]]:
    """(sample indices, t_cycle_s) of every complete task cycle, in order (see last_cycle)."""
    t = np.asarray(t_s, dtype=np.float64)
    half = _half_step_s(t)
    ends = np.sort(np.asarray(cycle_end_s, dtype=np.float64))
    ends = ends[(ends <= t[-1] + half) & (ends > t[0] + half)] if t.size else ends[:0]
    out, start = [], float(t[0]) if t.size else 0.0
    for k, end in enumerate(ends):
        lo = (t > start + half) if k else (t >= start)
        out.append((np.flatnonzero(lo & (t <= end + half)), float(end) - start))
        start = float(end)
    return out


def period_of_table(t_s) -> float:
    """Period of a table taken as exactly one period, sampled without repeating its first sample:
    last t - first t + one sample interval (the median step)."""
    t = np.asarray(t_s, dtype=np.float64)
    return float(t[-1] - t[0]) + 2.0 * _half_step_s(t)


class PeriodicEstimate:
    """The fatigue node's live steady-state estimate: keeps the samples of the task cycle under
    way; at each cycle end, the damage per cycle of the cycle just completed (analyse_period).
    A cycle longer than MAX_HELD_SAMPLES samples is not held (its oldest samples are dropped) and
    gives no estimate, so a stream that never marks a cycle end stays in bounded memory."""

    def __init__(self, *, angles_deg=None, haigh: str = "fkm", miner: str = "original"):
        self.angles_deg = angles_deg
        self.haigh, self.miner = haigh, miner
        self._chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._points: list[str] = []
        self.start_s: float | None = None     # previous cycle end (None: the run's first sample)
        self.results: dict[str, PointLifetime] = {}
        self.cycles = 0                        # cycles completed and analysed
        self._held = 0
        self._overflow = False

    def reset(self) -> None:
        """A new run: forget the samples and the estimate."""
        self.__init__(angles_deg=self.angles_deg, haigh=self.haigh, miner=self.miner)

    def feed(self, points, t_s, sigma_pa, tau_pa) -> None:
        """Samples of the run in time order: t_s (n,) [s], sigma_pa, tau_pa (n, len(points)) [Pa]."""
        if list(points) != self._points:
            self._chunks, self._held = [], 0
            self._points = list(points)
        t = np.asarray(t_s, dtype=np.float64)
        self._chunks.append((t, np.asarray(sigma_pa, dtype=np.float64).reshape(t.size, -1),
                             np.asarray(tau_pa, dtype=np.float64).reshape(t.size, -1)))
        self._held += t.size
        while self._held > MAX_HELD_SAMPLES and len(self._chunks) > 1:
            self._held -= self._chunks.pop(0)[0].size
            self._overflow = True

    def cycle_end(self, end_s: float, material_for) -> dict[str, PointLifetime]:
        """Close the cycle ending at end_s [s] (all its samples fed): the per-point damage per
        cycle of it, material_for(point) giving the Material; {} if it has fewer than 3 samples."""
        if not self._chunks:
            self.start_s = float(end_s)
            return {}
        t = np.concatenate([c[0] for c in self._chunks])
        sigma = np.concatenate([c[1] for c in self._chunks])
        tau = np.concatenate([c[2] for c in self._chunks])
        half = _half_step_s(t)
        start = float(t[0]) if self.start_s is None else self.start_s
        keep = t > end_s + half
        mine = ~keep if self.start_s is None else (~keep & (t > start + half))
        self._chunks = [(t[keep], sigma[keep], tau[keep])] if keep.any() else []
        self._held = int(keep.sum())
        self.start_s = float(end_s)
        overflow, self._overflow = self._overflow, False
        if overflow or int(mine.sum()) < MIN_PERIOD_SAMPLES:
            return {}
        out = {}
        for j, p in enumerate(self._points):
            out[p] = analyse_period(sigma[mine, j], tau[mine, j], material_for(p), t_cycle_s=float(end_s) - start,
                                    name=p, angles_deg=self.angles_deg, haigh=self.haigh, miner=self.miner)
        self.results = out
        self.cycles += 1
        return out
