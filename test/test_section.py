"""Cross-section properties and stress recovery against hand formulas and a torsion FD reference."""

import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl
from hypothesis import given, settings
from hypothesis import strategies as st

from flexrobot_common.errors import UserError
from flexrobot_sim.dynamics.section import (
    LOAD_NAMES,
    HollowCircle,
    HollowRectangle,
    HollowSquare,
    make_section,
)

A, T = 0.035, 0.004


def corners(sec):
    return {p.name: (p.y_m, p.z_m) for p in sec.stress_points}


# ---------------------------------------------------------------- closed-form section properties
@pytest.mark.parametrize("t", [0.001, 0.004, 0.006])
def test_square_properties_closed_form(t):
    s = HollowSquare(A, t)
    assert s.area_m2 == pytest.approx(A**2 - (A - 2 * t) ** 2, rel=1e-13)
    i_hand = (A**4 - (A - 2 * t) ** 4) / 12
    assert s.I_y_m4 == pytest.approx(i_hand, rel=1e-13)
    assert s.I_z_m4 == s.I_y_m4  # symmetry
    assert s.A_m_m2 == pytest.approx((A - t) ** 2)
    assert s.perimeter_median_m == pytest.approx(4 * (A - t))
    assert s.I_t_bredt_m4 == pytest.approx(t * (A - t) ** 3, rel=1e-13)
    assert HollowSquare(A, t, torsion="bredt").I_t_m4 == pytest.approx(t * (A - t) ** 3, rel=1e-13)
    # EN 10219-2 form with R_c = 0: I_t = t^3 h/3 + 2 K A_h, K = 2 t A_h / h
    h, a_h = 4 * (A - t), (A - t) ** 2
    assert s.I_t_m4 == pytest.approx(t**3 * h / 3 + 2 * (2 * t * a_h / h) * a_h, rel=1e-13)
    assert s.mass_per_length(2700.0) == pytest.approx(2700.0 * (A**2 - (A - 2 * t) ** 2))


def test_rectangle_properties_closed_form():
    b, h, t = 0.03, 0.05, 0.003
    r = HollowRectangle(b, h, t)
    assert r.area_m2 == pytest.approx(b * h - (b - 2 * t) * (h - 2 * t), rel=1e-13)
    assert r.I_y_m4 == pytest.approx((b * h**3 - (b - 2 * t) * (h - 2 * t) ** 3) / 12, rel=1e-13)
    assert r.I_z_m4 == pytest.approx((h * b**3 - (h - 2 * t) * (b - 2 * t) ** 3) / 12, rel=1e-13)
    assert r.I_y_m4 > r.I_z_m4  # taller in z: stiffer against bending w
    # Bredt 4 A_m^2 t / p = 2 t (b-t)^2 (h-t)^2 / (b + h - 2t)  (Roark, hollow rectangle, uniform t)
    assert r.I_t_bredt_m4 == pytest.approx(2 * t * (b - t) ** 2 * (h - t) ** 2 / (b + h - 2 * t), rel=1e-13)
    assert corners(r)["c1"] == (b / 2, h / 2)


def test_rectangle_with_equal_sides_is_the_square():
    s, r = HollowSquare(A, T), HollowRectangle(A, A, T)
    for prop in ("area_m2", "I_y_m4", "I_z_m4", "I_t_m4", "A_m_m2", "W_t_m3"):
        assert getattr(r, prop) == pytest.approx(getattr(s, prop), rel=1e-14)
    loads = np.array([120.0, -30.0, 45.0, 7.0, -60.0, 25.0])
    for a, b in zip(s.stresses(*loads), r.stresses(*loads), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-14)


def test_circle_properties_closed_form():
    d, t = 0.04, 0.003
    c = HollowCircle(d, t)
    di = d - 2 * t
    assert c.area_m2 == pytest.approx(math.pi / 4 * (d**2 - di**2), rel=1e-13)
    assert c.I_y_m4 == pytest.approx(math.pi / 64 * (d**4 - di**4), rel=1e-13)
    assert c.I_z_m4 == c.I_y_m4
    assert c.I_t_m4 == pytest.approx(math.pi / 32 * (d**4 - di**4), rel=1e-13)  # exact polar moment
    rm = (d - t) / 2
    assert HollowCircle(d, t, torsion="bredt").I_t_m4 == pytest.approx(2 * math.pi * rm**3 * t, rel=1e-13)
    angles = [math.degrees(math.atan2(p.z_m, p.y_m)) % 360 for p in c.stress_points]
    np.testing.assert_allclose(angles, np.arange(0, 360, 45), atol=1e-9)
    assert [p.name for p in c.stress_points] == [f"p{k}" for k in range(8)]
    np.testing.assert_allclose([math.hypot(p.y_m, p.z_m) for p in c.stress_points], d / 2, rtol=1e-14)


# ---------------------------------------------------------------- stresses
def test_pure_bending_my_gives_navier_at_corners():
    s = HollowSquare(A, T)
    M = 50.0
    sigma, tau = s.stresses(0, 0, 0, 0, M, 0)
    names = s.point_names
    peak = M * (A / 2) / ((A**4 - (A - 2 * T) ** 4) / 12)
    for name, (_, z) in corners(s).items():
        assert sigma[names.index(name)] == pytest.approx(math.copysign(peak, z), rel=1e-12)
    np.testing.assert_array_equal(tau, 0.0)


def test_pure_bending_mz_sign_convention():
    s = HollowRectangle(0.03, 0.05, 0.002)
    M = 20.0
    sigma, _ = s.stresses(0, 0, 0, 0, 0, M)
    # sigma = -Mz y / I_z: compression on the +y side
    for k, (y, _) in enumerate(corners(s).values()):
        assert sigma[k] == pytest.approx(-M * y / s.I_z_m4, rel=1e-12)
    assert sigma[0] < 0 and sigma[1] > 0  # c1 at +y, c2 at -y


def test_axial_force_uniform():
    s = HollowCircle(0.04, 0.002)
    sigma, tau = s.stresses(1000.0, 0, 0, 0, 0, 0)
    np.testing.assert_allclose(sigma, 1000.0 / s.area_m2, rtol=1e-13)
    np.testing.assert_array_equal(tau, 0.0)


@pytest.mark.parametrize("sec", [HollowSquare(A, T, torsion="bredt"), HollowRectangle(0.03, 0.05, 0.002,
                                 torsion="bredt"), HollowCircle(0.04, 0.003, torsion="bredt")])
def test_bredt_torsion_shear(sec):
    Tq = 12.0
    sigma, tau = sec.stresses(0, 0, 0, Tq, 0, 0)
    np.testing.assert_allclose(tau, Tq / (2 * sec.A_m_m2 * sec.t_m), rtol=1e-13)
    np.testing.assert_array_equal(sigma, 0.0)


def test_square_bredt_hand_value():
    # A_m = (a - t)^2 for the square tube: tau = T / (2 (a-t)^2 t)
    _, tau = HollowSquare(A, T, torsion="bredt").stresses(0, 0, 0, 10.0, 0, 0)
    np.testing.assert_allclose(tau, 10.0 / (2 * (A - T) ** 2 * T), rtol=1e-13)


def test_circle_refined_torsion_is_exact_outer_surface_stress():
    d, t, Tq = 0.04, 0.004, 9.0
    _, tau = HollowCircle(d, t).stresses(0, 0, 0, Tq, 0, 0)
    np.testing.assert_allclose(tau, Tq * (d / 2) / (math.pi / 32 * (d**4 - (d - 2 * t) ** 4)), rtol=1e-13)


def test_transverse_shear_at_neutral_axis_matches_q_s_over_i_b():
    b, h, t = 0.03, 0.05, 0.002
    s = HollowRectangle(b, h, t, points="corners+midsides")
    names = s.point_names
    bm, hm = b - t, h - t
    Qz = 800.0
    # thin-walled first moment of the half section above the neutral axis, cut through two webs
    S_y = bm * t * hm / 2 + 2 * t * (hm / 2) ** 2 / 2
    _, tau = s.stresses(0, 0, Qz, 0, 0, 0)
    tau_hand = Qz * S_y / (s.I_y_m4 * 2 * t)
    assert tau[names.index("m1")] == pytest.approx(tau_hand, rel=1e-12)  # right web, ccw = +z
    assert tau[names.index("m3")] == pytest.approx(-tau_hand, rel=1e-12)  # left web, ccw = -z
    assert tau[names.index("m2")] == pytest.approx(0.0, abs=1e-9 * tau_hand)  # flange symmetry points
    assert tau[names.index("m4")] == pytest.approx(0.0, abs=1e-9 * tau_hand)
    # corner: shear flow of the half flange, Qz (bm t) (hm/2) / (2 I_y) / t
    assert abs(tau[names.index("c1")]) == pytest.approx(Qz * (bm / 2 * t) * (hm / 2) / s.I_y_m4 / t, rel=1e-12)
    Qy = 500.0
    S_z = hm * t * bm / 2 + 2 * t * (bm / 2) ** 2 / 2
    _, tau = s.stresses(0, Qy, 0, 0, 0, 0)
    tau_hand = Qy * S_z / (s.I_z_m4 * 2 * t)
    assert tau[names.index("m2")] == pytest.approx(-tau_hand, rel=1e-12)  # top flange, ccw = -y
    assert tau[names.index("m4")] == pytest.approx(tau_hand, rel=1e-12)
    assert tau[names.index("m1")] == pytest.approx(0.0, abs=1e-9 * tau_hand)
    _, tau_off = s.stresses(0, Qy, 0, 0, 0, 0, transverse_shear=False)
    np.testing.assert_array_equal(tau_off, 0.0)


def test_thin_circle_transverse_shear_peak_is_2q_over_a():
    c = HollowCircle(0.2, 0.0005)  # t/d = 1/400: thin-walled limit
    _, tau = c.stresses(0, 0, 100.0, 0, 0, 0)
    assert tau[0] == pytest.approx(2 * 100.0 / c.area_m2, rel=5e-3)  # p0 at +y: neutral axis, ccw = +z
    assert tau[2] == pytest.approx(0.0, abs=1e-9 * tau[0])  # p2 at +z


def test_vectorised_shapes_and_matrices():
    s = HollowSquare(A, T, points="corners+midsides")
    rng = np.random.default_rng(1)
    loads = rng.normal(size=(50, 6)) * [1e3, 1e2, 1e2, 10, 50, 50]
    sigma, tau = s.stresses(*loads.T)
    assert sigma.shape == tau.shape == (50, 8)
    c_sig, c_tau = s.stress_matrices()
    assert c_sig.shape == (6, 8) and len(LOAD_NAMES) == 6
    np.testing.assert_allclose(sigma, loads @ c_sig, rtol=1e-14)
    np.testing.assert_allclose(tau, loads @ c_tau, rtol=1e-14)
    # a row equals the scalar call; scalars broadcast against arrays
    s5, t5 = s.stresses(*loads[5])
    np.testing.assert_allclose(sigma[5], s5, rtol=1e-14)
    np.testing.assert_allclose(tau[5], t5, rtol=1e-14)
    sig_b, _ = s.stresses(loads[:, 0], 0, 0, 0, 0, 0)
    assert sig_b.shape == (50, 8)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1e4, 1e4), min_size=6, max_size=6),
       st.floats(0.01, 0.1), st.floats(0.01, 0.1), st.floats(0.05, 0.45))
def test_opposite_corners_bending_antisymmetry(loads, b, h, tfrac):
    # under the half turn (y, z) -> (-y, -z): N and torsion are symmetric, bending and Qy/Qz antisymmetric
    s = HollowRectangle(b, h, tfrac * min(b, h))
    sigma, tau = s.stresses(*loads)
    scale = abs(loads[0]) / s.area_m2 + (abs(loads[4]) + abs(loads[5])) * max(b, h) / min(s.I_y_m4, s.I_z_m4)
    assert sigma[0] + sigma[2] == pytest.approx(2 * loads[0] / s.area_m2, abs=1e-12 * scale + 1e-9)
    assert sigma[1] + sigma[3] == pytest.approx(2 * loads[0] / s.area_m2, abs=1e-12 * scale + 1e-9)
    tscale = abs(loads[3]) / s.W_t_m3 + (abs(loads[1]) + abs(loads[2])) / s.area_m2 * 10
    assert tau[0] + tau[2] == pytest.approx(2 * loads[3] / s.W_t_m3, abs=1e-12 * tscale + 1e-9)
    assert tau[1] + tau[3] == pytest.approx(2 * loads[3] / s.W_t_m3, abs=1e-12 * tscale + 1e-9)


# ---------------------------------------------------------------- torsion constant vs a numerical reference
def prandtl_torsion_fd(a, t, h):
    """Torsion constant and outer mid-side shear stress per unit torque of a sharp-cornered square tube.

    Prandtl stress function, 5-point finite differences (energy form): phi = 0 on the outer boundary,
    phi = C (unknown, one dof) on the hole, minimising int |grad phi|^2 - 4 int phi; J = 2 int phi dA.
    """
    n, m = round(a / h), round(t / h)
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    outer = (i == 0) | (i == n) | (j == 0) | (j == n)
    hole = (i >= m) & (i <= n - m) & (j >= m) & (j <= n - m)
    free = ~outer & ~hole
    num = np.full((n + 1, n + 1), -1)
    num[free] = np.arange(free.sum())
    num[hole] = nc = free.sum()
    rows, cols, vals = [], [], []
    for p, q in ((num[:-1, :], num[1:, :]), (num[:, :-1], num[:, 1:])):
        p, q = p.ravel(), q.ravel()
        for x, y in ((p, q), (q, p)):
            mk = (x >= 0) & (x != y)
            rows += [x[mk]]
            cols += [x[mk]]
            vals += [np.ones(mk.sum())]
            mk2 = mk & (y >= 0)
            rows += [x[mk2]]
            cols += [y[mk2]]
            vals += [-np.ones(mk2.sum())]
    K = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(nc + 1,) * 2)
    w = np.bincount(num[num >= 0], minlength=nc + 1) * h * h
    u = spl.spsolve(K, 2 * w)
    J = 2 * w @ u
    phi = np.where(num >= 0, u[np.maximum(num, 0)], 0.0)
    tau_mid = (4 * phi[1, n // 2] - phi[2, n // 2]) / (2 * h) / J  # second-order one-sided gradient
    return J, tau_mid


@pytest.mark.parametrize(("t", "bredt_low", "refined_low"), [(0.001, (0.010, 0.017), (0.009, 0.016)),
                                                             (0.004, (0.055, 0.075), (0.035, 0.052)),
                                                             (0.006, (0.095, 0.12), (0.045, 0.068))])
def test_torsion_constant_against_prandtl_fd(t, bredt_low, refined_low):
    h1, h2 = 0.25e-3, 0.125e-3
    J1, _ = prandtl_torsion_fd(A, t, h1)
    J2, tau2 = prandtl_torsion_fd(A, t, h2)
    # re-entrant 270 deg corners: energy error ~ h^(4/3); Richardson extrapolation
    J_ref = J2 + (J2 - J1) / (2 ** (4 / 3) - 1)
    s, sb = HollowSquare(A, t), HollowSquare(A, t, torsion="bredt")
    under_bredt = 1 - sb.I_t_m4 / J_ref
    under_refined = 1 - s.I_t_m4 / J_ref
    assert bredt_low[0] < under_bredt < bredt_low[1]  # DESIGN.md: Bredt 1-12 % low for t = 1..6 mm
    assert refined_low[0] < under_refined < refined_low[1]
    assert under_refined < under_bredt
    # outer-surface shear at mid-side per unit torque: refined within 1 %, Bredt clearly low
    _, tau_r = s.stresses(0, 0, 0, 1.0, 0, 0, transverse_shear=False)
    _, tau_b = sb.stresses(0, 0, 0, 1.0, 0, 0)
    assert tau_r[0] == pytest.approx(tau2, rel=0.01)
    assert tau_b[0] < 0.95 * tau2


# ---------------------------------------------------------------- construction and validation
def test_make_section_profiles_and_roundtrip():
    s = make_section({"profile": "hollow_square", "a": 0.035, "t": 0.004})
    assert s == HollowSquare(0.035, 0.004)
    r = make_section({"profile": "hollow_rectangle", "b": 0.03, "h": 0.05, "t": 0.002, "torsion": "bredt"})
    assert r == HollowRectangle(0.03, 0.05, 0.002, torsion="bredt")
    c = make_section({"profile": "hollow_circle", "d": 0.04, "t": 0.002, "n_points": 12})
    assert len(c.stress_points) == 12
    for sec in (s, r, c):
        assert make_section(sec.to_spec()) == sec


@pytest.mark.parametrize(("spec", "needle"), [
    ({"profile": "hollow_square", "a": 0.035, "t": 0.02}, "section.t = 0.02 m must be below half the edge a/2 = 0.0175 m"),
    ({"profile": "hollow_square", "a": 0.035, "t": 0.0175}, "section.t"),
    ({"profile": "hollow_square", "a": -0.035, "t": 0.001}, "section.a"),
    ({"profile": "hollow_square", "a": 0.035, "t": 0.0}, "section.t"),
    ({"profile": "hollow_square", "a": float("nan"), "t": 0.001}, "section.a"),
    ({"profile": "hollow_square", "a": "35mm", "t": 0.001}, "section.a"),
    ({"profile": "hollow_square", "a": True, "t": 0.001}, "section.a"),
    ({"profile": "hollow_rectangle", "b": 0.02, "h": 0.05, "t": 0.01}, "min(b, h)/2 = 0.01 m"),
    ({"profile": "hollow_circle", "d": 0.04, "t": 0.02}, "d/2 = 0.02 m"),
    ({"profile": "hollow_circle", "d": 0.04, "t": 0.002, "n_points": 0}, "section.n_points"),
    ({"profile": "hollow_square", "a": 0.035, "t": 0.004, "torsion": "exact"}, "section.torsion"),
    ({"profile": "hollow_square", "a": 0.035, "t": 0.004, "points": "all"}, "section.points"),
    ({"profile": "i_beam", "a": 0.035}, "section.profile = 'i_beam'"),
    ({"a": 0.035, "t": 0.004}, "section.profile is missing"),
    ({"profile": "hollow_square", "a": 0.035, "t": 0.004, "d": 0.1}, "section.d is not a key"),
    ({"profile": "hollow_square", "t": 0.004}, "section.a is missing"),
    ("hollow_square", "section must be a mapping"),
])
def test_make_section_errors_name_the_key(spec, needle):
    with pytest.raises(UserError) as exc:
        make_section(spec)
    assert needle in str(exc.value)


def test_error_prefix_is_the_yaml_key_path():
    with pytest.raises(UserError, match=r"^links\.1\.section\.t = 0\.02 m must be below"):
        make_section({"profile": "hollow_square", "a": 0.035, "t": 0.02}, where="links.1.section")
    with pytest.raises(UserError, match=r"^links\.0\.section\.q is not a key"):
        make_section({"profile": "hollow_square", "a": 0.035, "t": 0.004, "q": 1}, where="links.0.section")


def test_sections_are_frozen():
    s = HollowSquare(A, T)
    with pytest.raises(AttributeError):
        s.t_m = 0.001
