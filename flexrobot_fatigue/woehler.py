"""Synthetic Woehler (S-N) line through the knee point (N_D, sigma_D,a*) with slope k (paper Fig. 2).

    N(sigma_a) = N_D (sigma_D,a* / sigma_a)^k          for sigma_a > sigma_D,a*

Below the endurance amplitude the Miner variant decides (E. Haibach, "Betriebsfestigkeit",
Springer; FKM guideline 6th ed. 2012, ch. 2.4 / 4.4):
- "original"   (Miner original, the paper's case): N = inf, no damage;
- "elementary" (Miner elementary): the line continues with slope k;
- "haibach"    (Miner-Haibach): the line continues with the flatter slope 2k - 1.
A zero endurance amplitude (Goodman at sigma_m >= R_m) gives N = 0, i.e. infinite damage.
"""

import numpy as np
from numba import njit

from flexrobot_common.errors import choice_index

MINER_VARIANTS = ("original", "elementary", "haibach")
ORIGINAL, ELEMENTARY, HAIBACH = 0, 1, 2


def miner_code(variant: str) -> int:
    """Integer code of a Miner variant name (for the compiled kernels); UserError when unknown."""
    return choice_index(variant, MINER_VARIANTS, "Miner variant")


@njit(cache=True)
def _power(r, k):
    """r**k, by repeated multiplication when k is a small whole number (k = 5 in FKM): ~10x faster."""
    ki = int(k)
    if ki == k and 0 <= ki <= 64:
        return r ** ki
    return r ** k


@njit(cache=True)
def damage_per_cycle(sigma_a, sigma_D, k, N_D, variant):
    """1/N(sigma_a) of one full cycle: the damage it does on the synthetic Woehler line."""
    if sigma_a <= 0.0:
        return 0.0
    if sigma_D <= 0.0:
        return np.inf
    ratio = sigma_a / sigma_D
    if ratio > 1.0 or variant == ELEMENTARY:
        return _power(ratio, k) / N_D
    if variant == HAIBACH:
        return _power(ratio, 2.0 * k - 1.0) / N_D
    return 0.0


@njit(cache=True)
def _damage_per_cycle_array(sigma_a, sigma_D, k, N_D, variant):
    out = np.empty_like(sigma_a)
    for i in range(sigma_a.shape[0]):
        out[i] = damage_per_cycle(sigma_a[i], sigma_D[i], k, N_D, variant)
    return out


def cycles_to_failure(sigma_a_pa, sigma_D_pa, k: float, N_D: float, miner: str = "original"):
    """N(sigma_a) on the synthetic Woehler line through (N_D, sigma_D,a*); inf where no damage."""
    code = miner_code(miner)
    a = np.asarray(sigma_a_pa, dtype=np.float64)
    d = np.broadcast_to(np.asarray(sigma_D_pa, dtype=np.float64), a.shape)
    dmg = _damage_per_cycle_array(np.ascontiguousarray(a.ravel()), np.ascontiguousarray(d.ravel()),
                                  float(k), float(N_D), code).reshape(a.shape)
    with np.errstate(divide="ignore"):
        n = np.where(dmg > 0, 1.0 / np.where(dmg > 0, dmg, 1.0), np.inf)
    return float(n) if n.ndim == 0 else n
