"""Static strength of a critical point: its largest von Mises stress against R_e and R_m.

The fatigue analysis (Algorithm 2) assumes elastic, high-cycle loading; a point whose stress
reaches the yield strength R_e leaves that range (local plasticity), and one that reaches the
tensile strength R_m breaks at the first load, however small its Miner sum. The equivalent stress
of the beam root point (normal stress sigma, shear stress tau) is von Mises,
sigma_v = sqrt(sigma^2 + 3 tau^2) (e.g. FKM guideline, static strength assessment).
"""

import math
from dataclasses import dataclass

import numpy as np

OK = "ok"
YIELDS = "yields"        # max sigma_v > R_e: the elastic fatigue assessment does not hold
FAILS = "fails"          # max sigma_v > R_m: static failure, lifetime 0


@dataclass(frozen=True)
class StaticStrength:
    sigma_v_max_pa: float    # largest von Mises stress of the series [Pa]
    t_at_s: float            # when it occurs [s]
    R_e_pa: float
    R_m_pa: float

    @property
    def verdict(self) -> str:
        if self.sigma_v_max_pa > self.R_m_pa:
            return FAILS
        if self.sigma_v_max_pa > self.R_e_pa:
            return YIELDS
        return OK

    def describe(self, point: str) -> str:
        """One line for the user (stresses in MPa), empty when the point is statically sound."""
        v = self.verdict
        if v == OK:
            return ""
        limit, word = ((self.R_m_pa, "R_m"), "fails statically") if v == FAILS else \
            ((self.R_e_pa, "R_e"), "yields")
        reach = (f"{self.sigma_v_max_pa * 1e-6:.4g} MPa" if math.isfinite(self.sigma_v_max_pa)
                 else "beyond the float range")
        return (f"point {point} {word}: its von Mises stress reaches {reach} at "
                f"t = {self.t_at_s:.4g} s, above {limit[1]} = {limit[0] * 1e-6:.4g} MPa")


def static_strength(t_s, sigma_pa, tau_pa, material) -> StaticStrength:
    """Largest sqrt(sigma^2 + 3 tau^2) of the series and its time, with the material's R_e, R_m."""
    sigma = np.asarray(sigma_pa, dtype=np.float64)
    tau = np.asarray(tau_pa, dtype=np.float64)
    with np.errstate(over="ignore"):                     # beyond the float range: inf, still "fails"
        sv = np.hypot(sigma, math.sqrt(3.0) * tau)       # (hypot: no overflow of the squares)
    i = int(np.argmax(sv)) if sv.size else 0
    t = np.asarray(t_s, dtype=np.float64)
    return StaticStrength(sigma_v_max_pa=float(sv[i]) if sv.size else 0.0,
                          t_at_s=float(t[i]) if t.size else math.nan,
                          R_e_pa=float(material.R_e_pa), R_m_pa=float(material.R_m_pa))
