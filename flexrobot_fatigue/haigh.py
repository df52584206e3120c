"""Haigh diagram: the endurance amplitude sigma_D,a*(sigma_m) for a given mean stress (paper Fig. 2).

Default: the FKM four-region form (FKM guideline "Analytical strength assessment", 6th ed. 2012,
ch. 2.4 / 4.4, mean stress factor K_AK for overload case F1 = constant mean stress, the case of
Algorithm 2 where sigma_m* is given and sigma_D,a* is sought). With the fully reversed endurance
amplitude sigma_W and the mean-stress sensitivity M (0 <= M < 1), the regions are named by the
stress ratio R = sigma_min/sigma_max of the point on the diagram:

- region I,   R > 1 (sigma_m <= -sigma_W/(1 - M)):       sigma_D,a* = sigma_W / (1 - M)
- region II,  -inf <= R <= 0 (-sigma_W/(1 - M) < sigma_m <= sigma_W/(1 + M)):
                                                          sigma_D,a* = sigma_W - M sigma_m
- region III, 0 < R < 0.5 (sigma_W/(1 + M) < sigma_m < sigma_W (3 + M)/(1 + M)^2):
                                                          sigma_D,a* = sigma_W (1 + M/3)/(1 + M) - (M/3) sigma_m
- region IV,  R >= 0.5 (sigma_m >= sigma_W (3 + M)/(1 + M)^2):
                                                          sigma_D,a* = sigma_W (3 + M) / (3 (1 + M)^2)

The boundaries follow from the lines: R = -inf is sigma_max = 0 (sigma_m = -sigma_a), R = 0 is
sigma_min = 0 (sigma_m = sigma_a), R = 0.5 is sigma_m = 3 sigma_a; the curve is continuous there.

Option: Goodman, sigma_D,a* = sigma_W (1 - sigma_m/R_m) for sigma_m >= 0 (0 beyond R_m), and
sigma_W for compressive mean stress (no credit taken for compression).
"""

import numpy as np
from numba import njit

from flexrobot_common.errors import choice_index

HAIGH_METHODS = ("fkm", "goodman")
FKM, GOODMAN = 0, 1


def haigh_code(method: str) -> int:
    """Integer code of a Haigh method name (for the compiled kernels); UserError when unknown."""
    return choice_index(method, HAIGH_METHODS, "Haigh method")


@njit(cache=True)
def fkm_endurance_amplitude(sigma_m, sigma_W, M):
    """FKM four-region Haigh diagram, overload case F1 (see the module docstring), one value."""
    if sigma_m <= -sigma_W / (1.0 - M):
        return sigma_W / (1.0 - M)                                     # I:   R > 1
    if sigma_m <= sigma_W / (1.0 + M):
        return sigma_W - M * sigma_m                                   # II:  -inf <= R <= 0
    if sigma_m < sigma_W * (3.0 + M) / ((1.0 + M) * (1.0 + M)):
        return sigma_W * (1.0 + M / 3.0) / (1.0 + M) - M / 3.0 * sigma_m   # III: 0 < R < 0.5
    return sigma_W * (3.0 + M) / (3.0 * (1.0 + M) * (1.0 + M))         # IV:  R >= 0.5


@njit(cache=True)
def goodman_endurance_amplitude(sigma_m, sigma_W, R_m):
    """Goodman line sigma_W (1 - sigma_m/R_m), clipped to [0, sigma_W]."""
    if sigma_m <= 0.0:
        return sigma_W
    if sigma_m >= R_m:
        return 0.0
    return sigma_W * (1.0 - sigma_m / R_m)


@njit(cache=True)
def endurance_amplitude_scalar(sigma_m, sigma_W, M, R_m, method):
    """sigma_D,a*(sigma_m) for method code FKM or GOODMAN."""
    if method == GOODMAN:
        return goodman_endurance_amplitude(sigma_m, sigma_W, R_m)
    return fkm_endurance_amplitude(sigma_m, sigma_W, M)


@njit(cache=True)
def lowest_endurance_amplitude(sigma_W, M, method):
    """The smallest sigma_D,a* over all mean stresses: FKM region IV, 0 for Goodman."""
    if method == GOODMAN:
        return 0.0
    return sigma_W * (3.0 + M) / (3.0 * (1.0 + M) * (1.0 + M))


@njit(cache=True)
def _endurance_amplitude_array(sigma_m, sigma_W, M, R_m, method):
    out = np.empty_like(sigma_m)
    for i in range(sigma_m.shape[0]):
        out[i] = endurance_amplitude_scalar(sigma_m[i], sigma_W, M, R_m, method)
    return out


def endurance_amplitude(sigma_m_pa, material, method: str = "fkm"):
    """Endurance amplitude sigma_D,a* [Pa] at mean stress sigma_m [Pa] (array or scalar)."""
    code = haigh_code(method)
    s = np.asarray(sigma_m_pa, dtype=np.float64)
    out = _endurance_amplitude_array(np.ascontiguousarray(s.ravel()), material.sigma_W_pa,
                                     material.M_sigma, material.R_m_pa, code).reshape(s.shape)
    return float(out) if out.ndim == 0 else out


def fkm_region_boundaries(sigma_W: float, M: float) -> tuple[float, float, float]:
    """Mean stresses of the FKM region boundaries R = -inf (I|II), R = 0 (II|III), R = 0.5 (III|IV)."""
    return -sigma_W / (1.0 - M), sigma_W / (1.0 + M), sigma_W * (3.0 + M) / (1.0 + M) ** 2
