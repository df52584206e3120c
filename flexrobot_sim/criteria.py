"""End-effector quality criteria of a run (paper sec. 3.2) and the one table of criterion names.

The paper defines the criteria from the position error Delta r_E(t) = r_E,d(t) - r_E(t) and/or
the orientation error Delta phi_E(t) between the desired and the actual end-effector frame, as
"the errors whole time evolution or the maximum error J_osc = max |Delta r_E|". Here:

- J_osc_pos_max = max_t |Delta r_E(t)|                                   (m; the paper's J_osc)
- J_osc_rot_max = max_t angle(R_d(t)^T R_a(t))                             (rad)
- J_osc_rms     = sqrt(mean_t |Delta r_E(t)|^2), over the uniformly sampled task (m)
- J_residual    = max over the dwells of the peak-to-peak Delta r_E while the arm rests after a move (m)
- t_settle      = max over the moves of the time from the move's stop until Delta r_E stays within
                  settle_tol of its value at rest (s)
- J_elastic     = max_t |r_E(t) - r_E,rigid(t)|, r_E,rigid: same joint angles, elastic coordinates 0 (m)

CRITERIA maps every criterion name (and J_m, the mass criterion of the study) to its results
column, unit and axis label: the study, its figures and report, and the optimiser all read
objectives through it. Pure numpy, vectorised over the samples (loops run over dwells only).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from flexrobot_common.errors import UserError

DEFAULT_SETTLE_TOL_M = 5e-4          # settling band: 0.5 mm, a pick-and-place cell's usual tolerance


@dataclass(frozen=True)
class Criterion:
    """A criterion: results column (SI value), SI unit, axis label, and the display unit/factor."""

    name: str
    column: str
    unit: str
    label: str
    display_unit: str
    display_factor: float            # display value = SI value * display_factor

    def axis_label(self) -> str:
        return f"{self.label} [{self.display_unit}]"


CRITERIA: dict[str, Criterion] = {c.name: c for c in (
    Criterion("J_m", "J_m_percent", "%", "mass change J_m", "%", 1.0),
    Criterion("J_osc_pos_max", "J_osc_m", "m", "max. end-effector error J_osc", "mm", 1e3),   # Fig. 4's label
    Criterion("J_osc_rot_max", "J_osc_rot_max_rad", "rad", "max. end-effector orientation error J_osc_rot_max",
              "mrad", 1e3),
    Criterion("J_osc_rms", "J_osc_rms_m", "m", "RMS end-effector position error J_osc_rms", "mm", 1e3),
    Criterion("J_residual", "J_residual_m", "m", "residual vibration (peak-to-peak at rest) J_residual", "mm",
              1e3),
    Criterion("t_settle", "t_settle_s", "s", "settling time after a move t_settle", "s", 1.0),
    Criterion("J_elastic", "J_elastic_m", "m", "elastic end-effector deflection J_elastic", "mm", 1e3),
)}
ALIASES = {"J_osc": "J_osc_pos_max"}            # the paper's (and the first study's) name
RUN_CRITERIA = tuple(n for n in CRITERIA if n != "J_m")    # computed from a run (J_m needs m_0)
DEFAULT_OBJECTIVES = ("J_m", "J_osc_pos_max")   # the paper's eq. (3)


def criterion(name: str, where: str = "objectives") -> Criterion:
    """The Criterion of a name (or alias), else UserError naming the known ones."""
    key = ALIASES.get(name, name) if isinstance(name, str) else name
    if not isinstance(key, str) or key not in CRITERIA:
        raise UserError(f"{where}: unknown criterion {name!r} (known: {', '.join([*CRITERIA, *ALIASES])})")
    return CRITERIA[key]


def check_settle_tol(value, where: str = "settle_tol_m") -> float:
    """settle_tol as a positive finite float (m), else UserError."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise UserError(f"{where} = {value!r} must be a positive length in m (e.g. 0.0005 for 0.5 mm)")
    return float(value)


@dataclass(frozen=True)
class Criteria:
    """The run criteria (SI); t_settle_bound: some move had not settled by the end of its dwell,
    so t_settle is that dwell's length (a lower bound); dwell_windows_s: the [t_stop, t_next_start]
    of the dwells J_residual and t_settle look at (drawn on the review's error plot)."""

    J_osc_pos_max: float
    J_osc_rot_max: float
    J_osc_rms: float
    J_residual: float
    t_settle: float
    J_elastic: float
    settle_tol_m: float
    t_settle_bound: bool = False
    dwell_windows_s: tuple = ()

    def values(self) -> dict[str, float]:
        """{criterion name: SI value} of the run criteria."""
        return {n: float(getattr(self, n)) for n in RUN_CRITERIA}

    def columns(self) -> dict[str, float]:
        """{results column: SI value} of the run criteria."""
        return {CRITERIA[n].column: v for n, v in self.values().items()}

    def to_dict(self) -> dict:
        d = asdict(self)
        d["dwell_windows_s"] = [list(map(float, w)) for w in self.dwell_windows_s]
        return d


# --- the criteria, one function each ----------------------------------------------------------
def rotation_angle_rad(R_d, R_a) -> np.ndarray:
    """Angle (n,) of the rotation R_d^T R_a mapping the desired frame onto the actual one (sec. 3.2
    Delta phi_E as one rotation, not a difference of Euler angles): theta = atan2(|vee(M - M^T)|,
    tr M - 1), exact to round-off over [0, pi] where arccos((tr - 1) / 2) loses half the digits
    near 0 and pi."""
    R_d = np.asarray(R_d, dtype=float).reshape(-1, 3, 3)
    R_a = np.asarray(R_a, dtype=float).reshape(-1, 3, 3)
    M = np.einsum("nji,njk->nik", R_d, R_a)
    skew = np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], axis=1)
    return np.arctan2(np.linalg.norm(skew, axis=1), np.trace(M, axis1=1, axis2=2) - 1.0)


def J_osc_pos_max(err_m) -> float:
    """max_t |Delta r_E(t)| (m), paper sec. 3.2 J_osc."""
    err = np.asarray(err_m, dtype=float).reshape(-1, 3)
    return float(np.linalg.norm(err, axis=1).max(initial=0.0))


def J_osc_rot_max(angle_rad) -> float:
    """max_t of the orientation error angle (rad), paper sec. 3.2 Delta phi_E."""
    return float(np.max(np.asarray(angle_rad, dtype=float), initial=0.0))


# Sum of squares in blocks of fixed global sample index: a streamed run (any chunking) and the whole
# run add exactly the same numbers in the same order, so their J_osc_rms agree to the last bit.
RMS_BLOCK = 4096


def _squared_norms(err_m) -> np.ndarray:
    err = np.asarray(err_m, dtype=float).reshape(-1, 3)
    return np.einsum("ni,ni->n", err, err)


def _block_sums(sq) -> list[float]:
    """Sums of consecutive RMS_BLOCK-sample blocks of sq (the last one may be short)."""
    return [float(np.sum(sq[i:i + RMS_BLOCK])) for i in range(0, sq.size, RMS_BLOCK)]


def J_osc_rms(err_m) -> float:
    """sqrt(mean_t |Delta r_E(t)|^2) (m): the error's whole time evolution (paper sec. 3.2) on the
    uniform sample grid."""
    sq = _squared_norms(err_m)
    return math.sqrt(math.fsum(_block_sums(sq)) / sq.size) if sq.size else 0.0


def J_elastic(ee_actual_m, ee_rigid_m) -> float:
    """max_t |r_E(t) - r_E,rigid(t)| (m): the end-effector deflection the structure causes, apart
    from the control lag (r_E,rigid: the same joint angles q_A with the elastic coordinates 0)."""
    d = np.asarray(ee_actual_m, dtype=float).reshape(-1, 3) - np.asarray(ee_rigid_m, dtype=float).reshape(-1, 3)
    return float(np.linalg.norm(d, axis=1).max(initial=0.0))


def dwell_windows(segment_start_s, segment_times_s, dwell_s, t_cycle_s: float,
                  cycles: int) -> tuple[np.ndarray, np.ndarray]:
    """(m, 2) [t_stop, t_next_start] of every dwell that follows a move, over `cycles` cycles of the
    pick-and-place trajectory (trajectory.Trajectory: move k ends at its start + duration and rests
    dwell_s[(k + 1) % K] at waypoint (k + 1) % K), and (m,) that waypoint's index; dwells of zero
    length are left out."""
    start = np.asarray(segment_start_s, dtype=float)
    T = np.asarray(segment_times_s, dtype=float)
    K = start.size
    dwell_after = np.roll(np.asarray(dwell_s, dtype=float), -1)
    stop = (np.arange(int(cycles))[:, None] * float(t_cycle_s) + (start + T)[None, :]).ravel()
    end = stop + np.tile(dwell_after, int(cycles))
    waypoint = np.tile((np.arange(K) + 1) % K, int(cycles))
    keep = end > stop
    return np.stack([stop[keep], end[keep]], axis=1), waypoint[keep]


def _diameter(points: np.ndarray, chunk: int = 512) -> float:
    """Largest distance between two of the points (k, 3). The farthest pair are vertices of the
    points' convex hull (Qhull, scipy.spatial.ConvexHull), so only those are compared, pair by pair
    in row chunks (O(h^2) work for h hull vertices, O(chunk h) memory); a flat or degenerate cloud,
    where Qhull finds no 3-D hull, compares every point."""
    points = np.asarray(points, dtype=float)
    if points.shape[0] > 16:
        try:
            points = points[ConvexHull(points).vertices]
        except QhullError:
            pass
    best = 0.0
    for i in range(0, points.shape[0], chunk):
        d = points[i:i + chunk, None, :] - points[None, :, :]
        best = max(best, float(np.sqrt(np.einsum("abi,abi->ab", d, d).max(initial=0.0))))
    return best


def window_masks(t_s, windows) -> list[np.ndarray]:
    """Boolean sample masks of each window [t_stop, t_next_start] (ends included, 1e-9 s slack for
    the sample grid's round-off)."""
    t = np.asarray(t_s, dtype=float)
    return [(t >= lo - 1e-9) & (t <= hi + 1e-9) for lo, hi in np.asarray(windows, dtype=float).reshape(-1, 2)]


def J_residual(t_s, err_m, windows) -> float:
    """max over the dwells of the peak-to-peak position error at rest (m): the diameter of the set
    of Delta r_E(t) over the dwell (for a straight-line ringing of amplitude a: 2 a), the residual
    vibration a pick-and-place cell waits for (paper sec. 3.2, the error's time evolution)."""
    err = np.asarray(err_m, dtype=float).reshape(-1, 3)
    return max((_diameter(err[m]) for m in window_masks(t_s, windows) if m.any()), default=0.0)


def settling_times(t_s, err_m, windows, settle_tol_m: float, rest_m=None) -> tuple[np.ndarray, np.ndarray]:
    """Per dwell: the settling time after the move stopped (s) and whether it settled in the dwell.

    Settled from the first sample after which |Delta r_E(t) - Delta r_E,rest| <= settle_tol_m for
    the rest of the dwell; Delta r_E,rest is rest_m[i] (the error at rest, e.g. the static sag) or,
    when not given, the dwell's last sample. The exact leaving time of the band lies within one
    sample before it. A dwell still outside the band at its end gives its whole length, not settled.
    """
    tol = check_settle_tol(settle_tol_m)
    t = np.asarray(t_s, dtype=float)
    err = np.asarray(err_m, dtype=float).reshape(-1, 3)
    windows = np.asarray(windows, dtype=float).reshape(-1, 2)
    out, settled = np.zeros(len(windows)), np.ones(len(windows), dtype=bool)
    for i, m in enumerate(window_masks(t, windows)):
        idx = np.flatnonzero(m)
        if idx.size == 0:
            continue
        ref = err[idx[-1]] if rest_m is None else np.asarray(rest_m, dtype=float)[i]
        outside = np.linalg.norm(err[idx] - ref, axis=1) > tol
        if not outside.any():
            continue
        k = int(np.flatnonzero(outside)[-1])
        if k == idx.size - 1:
            out[i], settled[i] = windows[i, 1] - windows[i, 0], False
        else:
            out[i] = t[idx[k + 1]] - windows[i, 0]
    return out, settled


def run_criteria(t_s, ee_error_m, rot_error_rad, ee_elastic_m, windows, settle_tol_m: float = DEFAULT_SETTLE_TOL_M,
                 rest_m=None) -> Criteria:
    """All run criteria from the per-sample series: position error Delta r_E (n, 3), orientation
    error angle (n,), elastic deflection r_E - r_E,rigid (n, 3) and the dwell windows (m, 2)."""
    ts, settled = settling_times(t_s, ee_error_m, windows, settle_tol_m, rest_m)
    zero = np.zeros((1, 3))
    return Criteria(J_osc_pos_max=J_osc_pos_max(ee_error_m), J_osc_rot_max=J_osc_rot_max(rot_error_rad),
                    J_osc_rms=J_osc_rms(ee_error_m), J_residual=J_residual(t_s, ee_error_m, windows),
                    t_settle=float(ts.max(initial=0.0)),
                    J_elastic=J_elastic(ee_elastic_m, zero) if np.size(ee_elastic_m) else 0.0,
                    settle_tol_m=float(settle_tol_m), t_settle_bound=bool((~settled).any()),
                    dwell_windows_s=_window_tuple(windows))


def _window_tuple(windows) -> tuple:
    return tuple((float(lo), float(hi)) for lo, hi in np.asarray(windows, dtype=float).reshape(-1, 2))


class CriteriaAccumulator:
    """run_criteria over consecutive chunks of a run (a streaming simulation): the maxima and the
    sum of squares run on; the samples inside a dwell are kept until the dwell has ended, then its
    peak-to-peak and settling time are taken on exactly the samples run_criteria would use."""

    def __init__(self, windows, settle_tol_m: float = DEFAULT_SETTLE_TOL_M, rest_m=None):
        self.windows = np.asarray(windows, dtype=float).reshape(-1, 2)
        self.rest_m = None if rest_m is None else np.asarray(rest_m, dtype=float).reshape(-1, 3)
        self.settle_tol_m = check_settle_tol(settle_tol_m)
        self.pos = self.rot = self.el = 0.0
        self.n = 0
        self._sq_blocks: list[float] = []               # sums of the completed RMS_BLOCK blocks
        self._sq_open = np.empty(0)                     # squared norms of the block still open
        self.residual = self.t_settle = 0.0
        self.bound = False
        self._next = 0                                  # first dwell not yet evaluated
        self._t = np.empty(0)
        self._err = np.empty((0, 3))

    def update(self, t_s, ee_error_m, rot_error_rad, ee_elastic_m) -> None:
        t = np.asarray(t_s, dtype=float)
        err = np.asarray(ee_error_m, dtype=float).reshape(-1, 3)
        if t.size == 0:
            return
        self.pos = max(self.pos, J_osc_pos_max(err))
        self.rot = max(self.rot, J_osc_rot_max(rot_error_rad))
        if np.size(ee_elastic_m):
            self.el = max(self.el, J_elastic(ee_elastic_m, np.zeros((1, 3))))
        open_sq = np.concatenate([self._sq_open, _squared_norms(err)])
        n_full = open_sq.size - open_sq.size % RMS_BLOCK
        self._sq_blocks += _block_sums(open_sq[:n_full])
        self._sq_open = open_sq[n_full:]
        self.n += t.size
        inside = np.zeros(t.size, dtype=bool)
        for m in window_masks(t, self.windows[self._next:]):
            inside |= m
        self._t = np.concatenate([self._t, t[inside]])
        self._err = np.concatenate([self._err, err[inside]])
        self._close(float(t[-1]))

    def _close(self, t_last: float) -> None:
        """Evaluate the dwells that ended by t_last and drop their samples."""
        while self._next < len(self.windows) and self.windows[self._next, 1] <= t_last + 1e-9:
            self._evaluate(self._next)
            self._next += 1
        if self._next < len(self.windows):
            keep = self._t >= self.windows[self._next, 0] - 1e-9
            self._t, self._err = self._t[keep], self._err[keep]

    def _evaluate(self, i: int) -> None:
        w = self.windows[i:i + 1]
        self.residual = max(self.residual, J_residual(self._t, self._err, w))
        rest = None if self.rest_m is None else self.rest_m[i:i + 1]
        ts, settled = settling_times(self._t, self._err, w, self.settle_tol_m, rest)
        self.t_settle = max(self.t_settle, float(ts[0]))
        self.bound |= not bool(settled[0])

    def result(self) -> Criteria:
        """The criteria of the samples so far (dwells still open are evaluated on what they have)."""
        res, ts, bound = self.residual, self.t_settle, self.bound
        for i in range(self._next, len(self.windows)):
            self._evaluate(i)
        out = Criteria(J_osc_pos_max=self.pos, J_osc_rot_max=self.rot,
                       J_osc_rms=(math.sqrt(math.fsum(self._sq_blocks + _block_sums(self._sq_open)) / self.n)
                                  if self.n else 0.0), J_residual=self.residual,
                       t_settle=self.t_settle, J_elastic=self.el, settle_tol_m=self.settle_tol_m,
                       t_settle_bound=self.bound, dwell_windows_s=_window_tuple(self.windows))
        self.residual, self.t_settle, self.bound = res, ts, bound
        return out


__all__ = ["CriteriaAccumulator", "ALIASES", "CRITERIA", "Criteria", "Criterion", "DEFAULT_OBJECTIVES", "DEFAULT_SETTLE_TOL_M",
           "RUN_CRITERIA", "J_elastic", "J_osc_pos_max", "J_osc_rms", "J_osc_rot_max", "J_residual",
           "check_settle_tol", "criterion", "dwell_windows", "rotation_angle_rad", "run_criteria",
           "settling_times", "window_masks"]
