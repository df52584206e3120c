"""Elastic motor-gearbox unit (paper section 2.1).

Coordinates: q_M, the motor angle referred to the gear output side (rotor speed Omega_M = i_G dq_M),
and q_A, the link-side angle.  The gear transmits tau_gear = c (q_M - q_A) + d (dq_M - dq_A); the
rotor inertia J_M (motor shaft) appears on q_M as J_M i_G^2.  All torques are referred to the output
side (tau_max too).  Neglected: the rotor's gyroscopic coupling with the carrier's rotation and the
rotor's share of the carrier's inertia (i_G >> 1 makes J_M i_G^2 the only significant rotor term;
the rotor mass belongs to the housing).
"""

from dataclasses import dataclass

from .jit import kernel


@dataclass(frozen=True)
class Gearbox:
    ratio: float                  # i_G, motor speed / output speed
    stiffness_nm_rad: float       # c
    damping_nms_rad: float        # d
    rotor_inertia_kgm2: float     # J_M on the motor shaft
    torque_max_nm: float          # motor torque limit referred to the output side

    @property
    def reflected_inertia_kgm2(self) -> float:
        """Rotor inertia seen at the output side, J_M i_G^2."""
        return self.rotor_inertia_kgm2 * self.ratio**2


@kernel
def gear_torque(c, d, q_M, q_A, dq_M, dq_A):
    """tau_gear = c (q_M - q_A) + d (dq_M - dq_A) [N m] (paper section 2.1), the one place it is written:
    scalars for one joint, or arrays broadcast over joints and samples (numba and plain numpy arrays)."""
    return c * (q_M - q_A) + d * (dq_M - dq_A)
