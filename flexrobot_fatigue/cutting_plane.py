"""Method of the critical cutting plane (paper section 4.2, eq. 7) and Tresca's mapping.

For a plane at angle phi to the cross-section, the shear stress from the normal stress sigma and
the shear stress tau at a point of a beam is

    tau_phi(t) = -sigma(t) sin(2 phi) / 2 + tau(t) cos(2 phi)                     (eq. 7)

so tau_phi = a(phi) sigma + b(phi) tau with a = -sin(2 phi)/2, b = cos(2 phi). Planes 180 deg
apart are the same plane; phi and phi + 90 deg carry opposite tau_phi.
"""

import numpy as np

from flexrobot_common.errors import UserError

DEFAULT_ANGLES = (0.0, 180.0, 1.0)    # start, stop (exclusive), step in degrees: 180 planes


def default_angles_deg() -> np.ndarray:
    """The paper's set of cutting angles: 0 to 179 deg in 1 deg steps."""
    return angles_from_range(*DEFAULT_ANGLES)


def angles_from_range(start_deg: float, stop_deg: float, step_deg: float) -> np.ndarray:
    """Angles start, start + step, ... below stop (like range), in degrees."""
    if not (np.isfinite(start_deg) and np.isfinite(stop_deg) and np.isfinite(step_deg)):
        raise UserError(f"cutting angles must be finite, got {start_deg}:{stop_deg}:{step_deg}")
    if step_deg <= 0:
        raise UserError(f"cutting angle step must be > 0, got {step_deg}")
    if stop_deg <= start_deg:
        raise UserError(f"cutting angle stop must exceed start, got {start_deg}:{stop_deg}")
    n = int(np.ceil((stop_deg - start_deg) / step_deg - 1e-9))
    if n > 100_000:
        raise UserError(f"{n} cutting angles is too many (at most 100000)")
    return start_deg + step_deg * np.arange(max(n, 1), dtype=np.float64)


def parse_angles(text: str) -> np.ndarray:
    """Angles from 'START:STOP:STEP' in degrees (stop exclusive), e.g. '0:180:1'."""
    parts = text.split(":")
    if len(parts) != 3:
        raise UserError(f"--angles must be START:STOP:STEP in degrees, got {text!r}")
    try:
        start, stop, step = (float(p) for p in parts)
    except ValueError:
        raise UserError(f"--angles must be three numbers START:STOP:STEP, got {text!r}") from None
    return angles_from_range(start, stop, step)


def as_angles_deg(angles_deg) -> np.ndarray:
    """Validated 1-D float array of cutting angles in degrees (None: the default set)."""
    if angles_deg is None:
        return default_angles_deg()
    a = np.atleast_1d(np.asarray(angles_deg, dtype=np.float64))
    if a.ndim != 1 or a.size == 0:
        raise UserError("cutting angles must be a non-empty 1-D list of degrees")
    if not np.all(np.isfinite(a)):
        raise UserError("cutting angles must be finite")
    return np.ascontiguousarray(a)


def plane_coefficients(angles_deg) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) with tau_phi = a sigma + b tau (eq. 7): a = -sin(2 phi)/2, b = cos(2 phi)."""
    two_phi = np.deg2rad(2.0 * as_angles_deg(angles_deg))
    return -0.5 * np.sin(two_phi), np.cos(two_phi)


def shear_on_planes(sigma_pa, tau_pa, angles_deg=None) -> np.ndarray:
    """tau_phi(t) for every plane (eq. 7): array (n_planes, n_samples) [Pa]."""
    a, b = plane_coefficients(angles_deg)
    sigma = np.asarray(sigma_pa, dtype=np.float64)
    tau = np.asarray(tau_pa, dtype=np.float64)
    return a[:, None] * sigma[None, :] + b[:, None] * tau[None, :]


def tresca(tau_m_pa, tau_a_pa):
    """Equivalent normal mean and amplitude by the maximum shear stress hypothesis (Tresca):
    sigma_m = 2 tau_m, sigma_a = 2 tau_a (paper section 4.2, Algorithm 2)."""
    return 2.0 * np.asarray(tau_m_pa, dtype=np.float64), 2.0 * np.asarray(tau_a_pa, dtype=np.float64)
