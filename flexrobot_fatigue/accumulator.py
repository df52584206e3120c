"""Streaming damage accumulator: Algorithm 2 on a history fed in chunks, in bounded memory.

Per cutting plane it keeps the ASTM E1049-85 rainflow stack (the residue: reversals not yet
closed into cycles, with strictly decreasing ranges), the last sample's tau_phi and direction
(the running peak or valley, not yet confirmed as a reversal) and the damage, cycle count and largest
utilisation sigma_a/sigma_D,a* of the cycles closed so far. A chunk boundary changes nothing the
counting sees, so any split gives the batch result bit for bit; result() counts the residue as
half cycles on a copy and leaves the state untouched. Memory is O(planes x residue length).

The compiled kernel fuses eq. 7 (tau_phi = a sigma + b tau), reversal detection, three-point
counting, Tresca, Haigh, Woehler and Miner per plane, so no (planes x samples) array is formed.
_periodic_planes is the same counting for one period closed on itself (periodic.py).
"""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import config as numba_config
from numba import njit

from flexrobot_common.errors import UserError

from .cutting_plane import as_angles_deg, plane_coefficients
from .haigh import HAIGH_METHODS, endurance_amplitude_scalar, haigh_code, lowest_endurance_amplitude
from .lifetime import PointLifetime, summarise
from .material import Material
from .woehler import MINER_VARIANTS, ORIGINAL, damage_per_cycle, miner_code

STATE_VERSION = 1


@njit(cache=True, error_model="numpy")
def _cycle(x1, x2, sigma_W, M, R_m, k, N_D, haigh, miner):
    """(damage of one full cycle, utilisation) for the tau_phi cycle x1 -> x2, Tresca-mapped:
    sigma_a = 2 tau_a = |x1 - x2|, sigma_m = 2 tau_m = x1 + x2."""
    sigma_a = abs(x1 - x2)
    sigma_D = endurance_amplitude_scalar(x1 + x2, sigma_W, M, R_m, haigh)
    util = sigma_a / sigma_D if sigma_D > 0.0 else np.inf
    return damage_per_cycle(sigma_a, sigma_D, k, N_D, miner), util


@njit(cache=True, error_model="numpy")
def _half_cycles(st, ns, D, C, U, sigma_W, M, R_m, k, N_D, haigh, miner):
    """(D, C, U) plus each range of the reversals st[:ns] counted as a half cycle (ASTM E1049-85,
    the residue's last step)."""
    for j in range(ns - 1):
        dd, u = _cycle(st[j], st[j + 1], sigma_W, M, R_m, k, N_D, haigh, miner)
        D += 0.5 * dd
        C += 0.5
        U = max(U, u)
    return D, C, U


@njit(cache=True, error_model="numpy", inline="always")
def _push(st, rg, ns, v, D, C, U, sigma_W, M, R_m, k, N_D, haigh, miner, floor):
    """Push reversal v onto the stack st[:ns] (rg[j] = |st[j] - st[j-1]|) and count per ASTM
    E1049-85 rainflow counting: with X = |v - top| and Y = rg[top], X >= Y counts Y, as a half
    cycle when Y holds the starting point (discarded), else as a full cycle (both points discarded)."""
    if ns == 0:
        st[0] = v
        return 1, D, C, U
    X = abs(v - st[ns - 1])
    while ns >= 2 and X >= rg[ns - 1]:
        Y = rg[ns - 1]
        d = 0.0
        # Y <= lowest endurance * min(1, U): no damage (Miner original) and no larger utilisation
        if miner != ORIGINAL or Y > floor * min(1.0, U):
            d, u = _cycle(st[ns - 2], st[ns - 1], sigma_W, M, R_m, k, N_D, haigh, miner)
            U = max(U, u)
        if ns == 2:
            D += 0.5 * d
            C += 0.5
            st[0] = st[1]
            ns = 1
        else:
            D += d
            C += 1.0
            ns -= 2
        X = abs(v - st[ns - 1])
    st[ns] = v
    rg[ns] = X
    return ns + 1, D, C, U


_BLOCK = 512    # samples per reversal-detection block (the buffer stays in L1 cache)
_PARALLEL_MIN = 200_000   # plane-samples per chunk from which threads pay off (_feed_threads)



@njit(cache=True, error_model="numpy", inline="always")
def _feed_plane(sigma, tau, ap, bp, st, rg, buf, i, ns, prev, d, D, C, U, fresh, sigma_W, M, R_m, k, N_D, haigh,
                miner, floor):
    """Advance one plane (tau_phi = ap sigma + bp tau; stack st, ranges rg) over the chunk from
    sample i; returns its new state (i, ns, prev, d, D, C, U). Stops early (i < n) only when the
    stack has less than a block of room, so the caller can grow the stacks and call again.

    prev is the last sample's tau_phi and d the sign of the last non-zero difference (0: no two
    distinct values yet). A sample turning the direction makes the previous sample a reversal;
    reversals are found branch-free per block into buf (a turn in noisy histories is a coin flip
    a branch would mispredict), then counted. The state goes in and out as scalars: passing the
    per-plane arrays instead cost ~0.15 us per plane and call, most of a short chunk's time.
    """
    n = sigma.shape[0]
    cap = st.shape[0]
    if fresh and i == 0:
        prev = ap * sigma[0] + bp * tau[0]
        d = 0
        i = 1
    while d == 0 and i < n:
        # before two distinct values there is no direction; the first value starts the history
        x = ap * sigma[i] + bp * tau[i]
        if x != prev:
            ns, D, C, U = _push(st, rg, ns, prev, D, C, U, sigma_W, M, R_m, k, N_D, haigh, miner, floor)
            d = 1 if x > prev else -1
        prev = x
        i += 1
    dprev = float(d)
    while i < n:
        if cap - ns < _BLOCK:
            break                       # at most one push per sample: keep room for a block
        stop = min(i + _BLOCK, n)
        m = 0
        for j in range(i, stop):
            x = ap * sigma[j] + bp * tau[j]
            sgn = (x > prev) * 1.0 - (x < prev) * 1.0
            buf[m] = prev
            m += sgn * dprev < 0.0      # the run turned: prev was a reversal
            dprev = sgn if sgn != 0.0 else dprev
            prev = x
        for j in range(m):
            ns, D, C, U = _push(st, rg, ns, buf[j], D, C, U, sigma_W, M, R_m, k, N_D, haigh, miner, floor)
        i = stop
    if dprev > 0.0:
        d = 1
    elif dprev < 0.0:
        d = -1
    return i, ns, prev, d, D, C, U


# nogil: threads run disjoint plane ranges at once (_feed_threads); one kernel for both paths,
# where numba's parallel=True variant cost ~4 s of cold compile for the same loop (issue 17)
@njit(cache=True, error_model="numpy", nogil=True)
def _feed_planes(sigma, tau, a, b, stacks, ranges, nstack, pending, direction, damage, cycles, util, pos,
                 fresh, p0, p1, sigma_W, M, R_m, k, N_D, haigh, miner):
    """Planes p0 .. p1 - 1 over a chunk from pos, with one reversal buffer (planes are independent)."""
    floor = lowest_endurance_amplitude(sigma_W, M, haigh)
    n = sigma.shape[0]
    buf = np.empty(_BLOCK)
    for p in range(p0, p1):
        if pos[p] < n:
            pos[p], nstack[p], pending[p], direction[p], damage[p], cycles[p], util[p] = _feed_plane(
                sigma, tau, a[p], b[p], stacks[p], ranges[p], buf, pos[p], nstack[p], pending[p], direction[p],
                damage[p], cycles[p], util[p], fresh, sigma_W, M, R_m, k, N_D, haigh, miner, floor)


_pool: ThreadPoolExecutor | None = None


def _threads() -> int:
    """Threads for the planes: NUMBA_NUM_THREADS (default: the cores; the study's pool workers set 1),
    as numba's own parallel regions would use."""
    return max(1, int(numba_config.NUMBA_NUM_THREADS))


def _feed_threads(args_before, args_after, n_planes: int) -> None:
    """_feed_planes over the planes split in one contiguous range per thread, each in a thread of a
    process-wide pool (the kernel releases the GIL)."""
    global _pool
    workers = min(_threads(), n_planes)
    if _pool is None:
        _pool = ThreadPoolExecutor(max_workers=_threads(), thread_name_prefix="flexrobot-planes")
    bounds = np.linspace(0, n_planes, workers + 1).round().astype(np.int64)
    jobs = [_pool.submit(_feed_planes, *args_before, int(p0), int(p1), *args_after)
            for p0, p1 in zip(bounds[:-1], bounds[1:], strict=True)]
    for job in jobs:
        job.result()


@njit(cache=True, error_model="numpy")
def _finish(stacks, ranges, nstack, pending, direction, damage, cycles, util, sigma_W, M, R_m, k, N_D, haigh,
            miner):
    """Per-plane totals with the pending point pushed and the residue counted as half cycles
    (on copies: the state is unchanged)."""
    P = nstack.shape[0]
    floor = lowest_endurance_amplitude(sigma_W, M, haigh)
    D_out = damage.copy()
    C_out = cycles.copy()
    U_out = util.copy()
    tmp = np.empty(stacks.shape[1] + 1)
    tmpr = np.empty(stacks.shape[1] + 1)
    for p in range(P):
        ns = nstack[p]
        if direction[p] == 0:
            continue  # fewer than two distinct values so far: no cycle
        for j in range(ns):
            tmp[j] = stacks[p, j]
            tmpr[j] = ranges[p, j]
        D = D_out[p]
        C = C_out[p]
        U = U_out[p]
        ns, D, C, U = _push(tmp, tmpr, ns, pending[p], D, C, U, sigma_W, M, R_m, k, N_D, haigh, miner, floor)
        D, C, U = _half_cycles(tmp, ns, D, C, U, sigma_W, M, R_m, k, N_D, haigh, miner)   # the residue
        D_out[p] = D
        C_out[p] = C
        U_out[p] = U
    return D_out, C_out, U_out


@njit(cache=True, error_model="numpy")
def _periodic_planes(sigma, tau, a, b, sigma_W, M, R_m, k, N_D, haigh, miner):
    """Per plane (D, C, U) of the period sigma, tau closed on itself: tau_phi = a sigma + b tau is
    counted from its global maximum round to that maximum again (ASTM E1049-85 repeated block)."""
    floor = lowest_endurance_amplitude(sigma_W, M, haigh)
    n = sigma.shape[0]
    P = a.shape[0]
    D_out = np.zeros(P)
    C_out = np.zeros(P)
    U_out = np.zeros(P)
    st = np.empty(n + 2)
    rg = np.empty(n + 2)
    for p in range(P):
        ap = a[p]
        bp = b[p]
        kmax = 0
        xmax = ap * sigma[0] + bp * tau[0]
        for j in range(1, n):
            x = ap * sigma[j] + bp * tau[j]
            if x > xmax:
                xmax = x
                kmax = j
        D = 0.0
        C = 0.0
        U = 0.0
        ns, D, C, U = _push(st, rg, 0, xmax, D, C, U, sigma_W, M, R_m, k, N_D, haigh, miner, floor)
        prev = xmax
        d = 0
        for m in range(1, n + 1):        # round the period back to its maximum
            j = (kmax + m) % n
            x = ap * sigma[j] + bp * tau[j]
            if x == prev:
                continue                 # a plateau is one point
            s = 1 if x > prev else -1
            if d != 0 and s != d:        # the run turned: prev was a reversal
                ns, D, C, U = _push(st, rg, ns, prev, D, C, U, sigma_W, M, R_m, k, N_D, haigh, miner, floor)
            d = s
            prev = x
        if d != 0:
            ns, D, C, U = _push(st, rg, ns, prev, D, C, U, sigma_W, M, R_m, k, N_D, haigh, miner, floor)
            # what is left is the second half of the largest cycle (its first half was counted)
            D, C, U = _half_cycles(st, ns, D, C, U, sigma_W, M, R_m, k, N_D, haigh, miner)
        D_out[p] = D
        C_out[p] = C
        U_out[p] = U
    return D_out, C_out, U_out


def _series(values, what: str) -> np.ndarray:
    a = np.asarray(values, dtype=np.float64)
    if a.ndim != 1:
        raise UserError(f"{what} must be a 1-D series, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        i = int(np.flatnonzero(~np.isfinite(a))[0])
        raise UserError(f"{what} has a non-finite value ({a[i]}) at sample {i}")
    return np.ascontiguousarray(a)


def check_times(t_s: np.ndarray, t_last_s: float | None) -> None:
    """UserError unless the chunk's times t_s (n >= 1, float s) increase strictly and start after
    t_last_s, the last sample fed before (None: nothing was)."""
    if t_s.shape[0] > 1:
        bad = t_s[1:] <= t_s[:-1]
        if bad.any():
            i = int(np.argmax(bad)) + 1
            raise UserError(f"time is not increasing at sample {i} (t = {float(t_s[i])!r} s after "
                            f"{float(t_s[i - 1])!r} s)")
    if t_last_s is not None and not t_s[0] > t_last_s:
        raise UserError(f"chunk starts at t = {float(t_s[0])!r} s, not after the previous sample "
                        f"t = {float(t_last_s)!r} s")


def _hex(a) -> list[str]:
    return [float(v).hex() for v in np.asarray(a, dtype=np.float64).ravel()]


def _unhex(items, what: str) -> np.ndarray:
    try:
        return np.array([float.fromhex(v) for v in items], dtype=np.float64)
    except (TypeError, ValueError):
        raise UserError(f"accumulator state: {what} is not a list of hex floats") from None


def load_kernels(material: Material) -> None:
    """Compile, or load from numba's cache, the kernels of feed() and result(), on a 3-sample
    history: a node calls this at start-up, so that its first message does not wait ~1 s."""
    acc = DamageAccumulator(material, angles_deg=[0.0])
    acc.feed(np.array([0.0, 1e-3, 2e-3]), np.array([0.0, 1.0, 0.0]), np.zeros(3))
    acc.result()


class DamageAccumulator:
    """Algorithm 2 over a stream of (t, sigma, tau) chunks; see the module docstring."""

    def __init__(self, material: Material, *, angles_deg=None, haigh="fkm", miner="original", name="point"):
        if not isinstance(material, Material):
            raise UserError(f"material must be a Material, got {type(material).__name__}")
        self.material = material
        self.name = str(name)
        self.haigh = haigh
        self.miner = miner
        self._haigh_code = haigh_code(haigh)
        self._miner_code = miner_code(miner)
        self.angles_deg = as_angles_deg(angles_deg).copy()
        self._a, self._b = plane_coefficients(self.angles_deg)
        P = self.angles_deg.shape[0]
        self._stacks = np.empty((P, 2 * _BLOCK))
        self._ranges = np.empty((P, 2 * _BLOCK))
        self._nstack = np.zeros(P, dtype=np.int64)
        self._pending = np.zeros(P)
        self._direction = np.zeros(P, dtype=np.int64)
        self._damage = np.zeros(P)
        self._cycles = np.zeros(P)
        self._util = np.zeros(P)
        self.n_samples = 0
        self.t_first_s: float | None = None
        self.t_last_s: float | None = None

    # -- feeding ------------------------------------------------------------------------------
    def _params(self):
        m = self.material
        return (float(m.sigma_W_pa), float(m.M_sigma), float(m.R_m_pa), float(m.k), float(m.N_D),
                self._haigh_code, self._miner_code)

    def feed(self, t_s, sigma_pa, tau_pa) -> None:
        """Add the next chunk: t_s strictly increasing and after every earlier sample [s]; sigma,
        tau [Pa] at the same samples."""
        t = _series(t_s, "t")
        sigma = _series(sigma_pa, "sigma")
        tau = _series(tau_pa, "tau")
        if not (t.shape == sigma.shape == tau.shape):
            raise UserError(f"t, sigma and tau differ in length ({t.size}, {sigma.size}, {tau.size})")
        n = t.shape[0]
        if n == 0:
            return
        check_times(t, self.t_last_s)
        pos = np.zeros(self._a.shape[0], dtype=np.int64)
        fresh = self.n_samples == 0
        P = self._a.shape[0]
        threads = n * P >= _PARALLEL_MIN and P > 1 and _threads() > 1
        while True:
            before = (sigma, tau, self._a, self._b, self._stacks, self._ranges, self._nstack, self._pending,
                      self._direction, self._damage, self._cycles, self._util, pos, fresh)
            if threads:
                _feed_threads(before, self._params(), P)
            else:
                _feed_planes(*before, 0, P, *self._params())
            if np.all(pos >= n):
                break
            self._grow()
            fresh = False
        if self.t_first_s is None:
            self.t_first_s = float(t[0])
        self.t_last_s = float(t[-1])
        self.n_samples += n

    def _grow(self) -> None:
        P, cap = self._stacks.shape
        for attr in ("_stacks", "_ranges"):
            bigger = np.empty((P, 2 * cap))
            bigger[:, :cap] = getattr(self, attr)
            setattr(self, attr, bigger)

    # -- results ------------------------------------------------------------------------------
    @property
    def t_task_s(self) -> float:
        """Time span of everything fed: last t - first t."""
        return 0.0 if self.t_first_s is None else self.t_last_s - self.t_first_s

    @property
    def residue_length(self) -> int:
        """Longest rainflow residue over the planes (what the memory grows with)."""
        return int(self._nstack.max(initial=0)) + 1

    @property
    def memory_bytes(self) -> int:
        """Bytes held by the per-plane state arrays (grows only with the residue)."""
        arrays = (self._stacks, self._ranges, self._nstack, self._pending, self._direction, self._damage,
                  self._cycles, self._util)
        return int(sum(a.nbytes for a in arrays))

    def result(self) -> PointLifetime:
        """Damage per plane with the residue counted as half cycles, D_max, critical angle and
        t_life = t_task / D_max; the state is unchanged (more chunks may follow)."""
        D, C, U = _finish(self._stacks, self._ranges, self._nstack, self._pending, self._direction, self._damage,
                          self._cycles, self._util, *self._params())
        return summarise(self.name, self.angles_deg, D, C, U, self.t_task_s, material=self.material.name,
                         haigh=self.haigh, miner=self.miner)

    # -- persistence --------------------------------------------------------------------------
    def to_state(self) -> dict:
        """JSON-serialisable state; floats as hex strings so they restore bit for bit (inf too)."""
        P = self._nstack.shape[0]
        return {
            "version": STATE_VERSION,
            "name": self.name,
            "material": {k: (v if k in ("name", "source") else float(v).hex())
                         for k, v in self.material.to_dict().items()},
            "haigh": self.haigh,
            "miner": self.miner,
            "angles_deg": _hex(self.angles_deg),
            "n_samples": int(self.n_samples),
            "t_first_s": None if self.t_first_s is None else self.t_first_s.hex(),
            "t_last_s": None if self.t_last_s is None else self.t_last_s.hex(),
            "stacks": [_hex(self._stacks[p, : self._nstack[p]]) for p in range(P)],
            "pending": _hex(self._pending),
            "direction": [int(v) for v in self._direction],
            "damage": _hex(self._damage),
            "cycles": _hex(self._cycles),
            "utilisation": _hex(self._util),
        }

    @classmethod
    def from_state(cls, state: dict) -> "DamageAccumulator":
        """Restore an accumulator saved by to_state(); UserError naming what is malformed."""
        if not isinstance(state, dict):
            raise UserError("accumulator state must be a JSON object")
        if state.get("version") != STATE_VERSION:
            raise UserError(f"accumulator state version {state.get('version')!r} is not {STATE_VERSION}")
        try:
            mat = dict(state["material"])
            for key, value in mat.items():
                if key not in ("name", "source"):
                    mat[key] = float.fromhex(value)
            material = Material.from_dict(mat)
            haigh, miner = state["haigh"], state["miner"]
            if haigh not in HAIGH_METHODS or miner not in MINER_VARIANTS:
                raise UserError(f"accumulator state: unknown haigh {haigh!r} or miner {miner!r}")
            acc = cls(material, angles_deg=_unhex(state["angles_deg"], "angles_deg"), haigh=haigh,
                      miner=miner, name=state["name"])
            P = acc.angles_deg.shape[0]
            stacks = [_unhex(s, "stacks") for s in state["stacks"]]
            arrays = {key: _unhex(state[key], key) for key in ("pending", "damage", "cycles", "utilisation")}
            direction = np.array([int(v) for v in state["direction"]], dtype=np.int64)
            if len(stacks) != P or direction.shape[0] != P or any(v.shape[0] != P for v in arrays.values()):
                raise UserError(f"accumulator state: per-plane lists do not all have {P} entries")
            if np.any(np.abs(direction) > 1):
                raise UserError("accumulator state: direction entries must be -1, 0 or 1")
            cap = 2 * _BLOCK + max((s.shape[0] for s in stacks), default=0)
            acc._stacks = np.empty((P, cap))
            acc._ranges = np.empty((P, cap))
            for p, s in enumerate(stacks):
                acc._stacks[p, : s.shape[0]] = s
                acc._ranges[p, 1 : s.shape[0]] = np.abs(np.diff(s))   # the same |difference| as pushed
                acc._nstack[p] = s.shape[0]
            acc._pending, acc._damage, acc._cycles, acc._util = (
                arrays["pending"], arrays["damage"], arrays["cycles"], arrays["utilisation"])
            acc._direction = direction
            acc.n_samples = int(state["n_samples"])
            acc.t_first_s = None if state["t_first_s"] is None else float.fromhex(state["t_first_s"])
            acc.t_last_s = None if state["t_last_s"] is None else float.fromhex(state["t_last_s"])
        except KeyError as exc:
            raise UserError(f"accumulator state lacks key {exc.args[0]!r}") from None
        except (TypeError, ValueError, AttributeError) as exc:
            raise UserError(f"accumulator state is malformed: {exc}") from None
        return acc


def analyse_point(t_s, sigma_pa, tau_pa, material, *, name="point", angles_deg=None, haigh="fkm",
                  miner="original") -> PointLifetime:
    """Algorithm 2 on a whole series: damage per plane, D_max, critical angle, lifetime.

    t_s: (n,) strictly increasing sample times [s]; sigma_pa, tau_pa: (n,) normal and shear stress
    at the point [Pa]; material: a Material; haigh: "fkm" | "goodman"; miner: "original" |
    "elementary" | "haibach". The batch result is the streaming accumulator fed in one chunk.
    """
    acc = DamageAccumulator(material, angles_deg=angles_deg, haigh=haigh, miner=miner, name=name)
    acc.feed(t_s, sigma_pa, tau_pa)
    return acc.result()
