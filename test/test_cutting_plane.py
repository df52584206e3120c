"""Critical cutting plane (paper eq. 7) against the plane-stress tensor transformation."""

import numpy as np
import pytest

from flexrobot_common.errors import UserError
from flexrobot_fatigue.cutting_plane import (
    angles_from_range,
    default_angles_deg,
    parse_angles,
    plane_coefficients,
    shear_on_planes,
    tresca,
)


def _rotated_shear(sigma, tau, phi_rad):
    """Shear stress on the plane rotated by phi: S' = R S R^T of S = [[sigma, tau], [tau, 0]]."""
    c, s = np.cos(phi_rad), np.sin(phi_rad)
    R = np.array([[c, s], [-s, c]])
    S = np.array([[sigma, tau], [tau, 0.0]])
    return (R @ S @ R.T)[0, 1]


def test_eq7_equals_tensor_transformation():
    rng = np.random.default_rng(0)
    sigma, tau = rng.normal(0, 100e6, 5), rng.normal(0, 50e6, 5)
    angles = np.array([0.0, 13.0, 45.0, 90.0, 121.5, 179.0])
    tp = shear_on_planes(sigma, tau, angles)
    assert tp.shape == (6, 5)
    for i, phi in enumerate(np.deg2rad(angles)):
        for j in range(5):
            assert tp[i, j] == pytest.approx(_rotated_shear(sigma[j], tau[j], phi), rel=1e-12, abs=1e-3)


def test_largest_plane_shear_is_the_mohr_radius():
    sigma, tau = 120e6, 35e6
    tp = shear_on_planes([sigma], [tau], angles_from_range(0.0, 180.0, 0.01))[:, 0]
    radius = np.hypot(sigma / 2, tau)            # Tresca: max shear = (sigma_1 - sigma_2) / 2
    assert np.abs(tp).max() == pytest.approx(radius, rel=1e-8)


def test_pure_axial_and_pure_torsion_planes():
    a, b = plane_coefficients([0.0, 45.0, 90.0, 135.0])
    np.testing.assert_allclose(a, [0.0, -0.5, 0.0, 0.5], atol=1e-16)
    np.testing.assert_allclose(b, [1.0, 0.0, -1.0, 0.0], atol=1e-15)


def test_tresca_doubles_mean_and_amplitude():
    sm, sa = tresca(np.array([-10.0, 3.0]), np.array([4.0, 5.0]))
    assert list(sm) == [-20.0, 6.0] and list(sa) == [8.0, 10.0]


def test_default_and_parsed_angles():
    d = default_angles_deg()
    assert d.size == 180 and d[0] == 0.0 and d[-1] == 179.0
    np.testing.assert_array_equal(parse_angles("0:180:1"), d)
    np.testing.assert_allclose(parse_angles("10:20:2.5"), [10.0, 12.5, 15.0, 17.5])


@pytest.mark.parametrize("text, match", [("0:180", "START:STOP:STEP"), ("a:b:c", "three numbers"),
                                         ("0:180:0", "step must be > 0"), ("10:5:1", "stop must exceed"),
                                         ("0:inf:1", "finite")])
def test_bad_angles_are_user_errors(text, match):
    with pytest.raises(UserError, match=match):
        parse_angles(text)
