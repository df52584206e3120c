"""Lifetime of a critical point by the critical cutting plane (paper Algorithm 2, eq. 5).

For every cutting angle phi: tau_phi(t) (eq. 7) -> rainflow cycles (ASTM E1049-85, residue as half
cycles) -> Tresca sigma_m = 2 tau_m, sigma_a = 2 tau_a -> Haigh sigma_D,a*(sigma_m) -> synthetic
Woehler N(sigma_a) -> D(phi) = sum n_i/N_i (Palmgren-Miner, eq. 6/8). Then D_max = max_phi D(phi),
the critical angle is its argmax and t_life = t_task / D_max (eq. 5), infinite when D_max = 0,
with t_task the time span of the series (last t - first t). That is the count of a history; the
steady state of a periodic load case (its cycle repeated forever, no residue) is periodic.py's
analyse_period, t_life = t_cycle / D_cycle.
"""

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class PointLifetime:
    name: str
    damage: float                  # D_max over the planes, for the series' duration t_task_s
    critical_angle_deg: float
    cycles: float                  # rainflow cycles on the critical plane (half cycles count 0.5)
    t_task_s: float
    lifetime_s: float              # t_task / D_max; math.inf when damage == 0
    angles_deg: np.ndarray
    damage_per_plane: np.ndarray
    cycles_per_plane: np.ndarray | None = None
    utilisation_per_plane: np.ndarray | None = None   # max_i sigma_a,i / sigma_D,a*(sigma_m,i) per plane
    material: str = ""
    haigh: str = "fkm"
    miner: str = "original"
    critical_index: int = 0        # index of the critical plane in angles_deg

    @property
    def lifetime_h(self) -> float:
        return self.lifetime_s / 3600.0

    @property
    def utilisation(self) -> float:
        """Largest sigma_a / sigma_D,a* of any cycle on the critical plane (>= 1 means damage)."""
        if self.utilisation_per_plane is None:
            return math.nan
        return float(self.utilisation_per_plane[self.critical_index])


def lifetime_from_damage(t_task_s: float, damage: float) -> float:
    """t_life = t_task / D (eq. 5): inf when D == 0, 0 when D is infinite."""
    if damage <= 0.0:
        return math.inf
    if math.isinf(damage):
        return 0.0
    return t_task_s / damage


def critical_plane(damage_per_plane: np.ndarray, utilisation_per_plane: np.ndarray | None) -> int:
    """Index of the critical plane: the largest damage; with no damage anywhere, the plane whose
    worst cycle comes closest to the endurance amplitude (first plane when there are no cycles)."""
    if damage_per_plane.size and damage_per_plane.max() > 0.0:
        return int(np.argmax(damage_per_plane))
    if utilisation_per_plane is not None and utilisation_per_plane.size:
        return int(np.argmax(utilisation_per_plane))
    return 0


def summarise(name, angles_deg, damage_per_plane, cycles_per_plane, utilisation_per_plane, t_task_s,
              material="", haigh="fkm", miner="original") -> PointLifetime:
    """PointLifetime from per-plane results (D_max, critical angle, t_life)."""
    i = critical_plane(damage_per_plane, utilisation_per_plane)
    damage = float(damage_per_plane[i])
    return PointLifetime(
        name=name, damage=damage, critical_angle_deg=float(angles_deg[i]), cycles=float(cycles_per_plane[i]),
        t_task_s=float(t_task_s), lifetime_s=lifetime_from_damage(float(t_task_s), damage),
        angles_deg=np.array(angles_deg, dtype=np.float64), damage_per_plane=damage_per_plane,
        cycles_per_plane=cycles_per_plane, utilisation_per_plane=utilisation_per_plane,
        material=material, haigh=haigh, miner=miner, critical_index=i)
