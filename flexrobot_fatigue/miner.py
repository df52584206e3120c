"""Palmgren-Miner linear damage accumulation (paper eq. 6 and 8, Algorithm 2).

Each counted cycle i (count n_i = 1 or 0.5) at equivalent mean sigma_m,i and amplitude sigma_a,i
does the damage n_i / N(sigma_a,i), N from the synthetic Woehler line through the Haigh endurance
amplitude sigma_D,a*(sigma_m,i); D = sum_i n_i / N_i, and D = 1 means failure.
"""

import numpy as np

from .cutting_plane import tresca
from .haigh import endurance_amplitude
from .rainflow import Cycles
from .woehler import cycles_to_failure


def cycle_damage(sigma_m_pa, sigma_a_pa, count, material, *, haigh: str = "fkm",
                 miner: str = "original") -> np.ndarray:
    """n_i / N_i of each cycle (equivalent normal stresses) [-]."""
    sigma_m = np.asarray(sigma_m_pa, dtype=np.float64)
    sigma_a = np.asarray(sigma_a_pa, dtype=np.float64)
    sigma_D = endurance_amplitude(sigma_m, material, haigh)
    N = cycles_to_failure(sigma_a, sigma_D, material.k, material.N_D, miner)
    with np.errstate(divide="ignore"):
        return np.where(np.isinf(N), 0.0, np.asarray(count, dtype=np.float64) / np.where(np.isinf(N), 1.0, N))


def miner_damage(sigma_m_pa, sigma_a_pa, count, material, *, haigh: str = "fkm",
                 miner: str = "original") -> float:
    """D = sum_i n_i / N(sigma_a,i) (eq. 6 with eq. 8)."""
    return float(np.sum(cycle_damage(sigma_m_pa, sigma_a_pa, count, material, haigh=haigh, miner=miner)))


def shear_cycles_damage(cycles: Cycles, material, *, haigh: str = "fkm", miner: str = "original") -> float:
    """Damage of rainflow cycles of a plane's shear stress tau_phi, mapped by Tresca
    (sigma_m = 2 tau_m, sigma_a = 2 tau_a)."""
    sigma_m, sigma_a = tresca(cycles.mean, cycles.amplitude)
    return miner_damage(sigma_m, sigma_a, cycles.count, material, haigh=haigh, miner=miner)
