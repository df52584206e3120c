"""Thin-walled tube cross-sections of the elastic links: section properties and stress recovery.

Profiles: `HollowSquare`, `HollowRectangle`, `HollowCircle` (outer dimensions, uniform wall), SI units.
They provide the stiffness data of the paper's eq. (2) (A, I_y, I_z, torsion constant I_t = I_D) and
the normal and shear stress at the critical points of the cross-section (paper section 4, xi_crit).

Conventions (the elastic model computes the section loads in these):
- Beam axis = local x (through the centroid = shear centre, all profiles are doubly symmetric);
  bending deflection v along local y, w along local z; the section is centred at y = z = 0.
- Section loads (N, Qy, Qz, Mx, My, Mz) are the internal force and moment resultants acting on the
  *positive* cut face (outward normal +x), components in the local frame, moments about the centroid:
  N = int sigma dA, My = int z sigma dA, Mz = -int y sigma dA, Mx = int (y tau_xz - z tau_xy) dA.
  Slice equilibrium without distributed load then gives dMy/dx = Qz, dMz/dx = -Qy.
  My bends in the x-z plane (deflection w), Mz in the x-y plane (deflection v).  From the Euler-
  Bernoulli curvatures (axial strain = -y v'' - z w''): My = -E I_y w'', Mz = +E I_z v'', Mx = G I_t theta'.
- Normal stress (Navier): sigma = N/A + My z / I_y - Mz y / I_z.
- Shear stress tau is the wall shear tau_xs on the positive face, with the wall tangent s running
  counter-clockwise about +x (from +y towards +z).  Torsion Mx > 0 gives tau > 0 everywhere.
  * torsion="bredt": tau = Mx / (2 A_m t)  (Bredt's first formula, thin-walled closed section).
  * torsion="refined" (default): rectangles use I_t = 4 A_m^2 t / p + p t^3 / 3 with the torsional
    section modulus W_t = I_t / (t + 2 A_m / p) (EN 10210-2 / EN 10219-2 hollow-section formulas
    with corner radius R_c = 0); the circle uses the exact annulus, I_t = pi (D^4 - d^4) / 32,
    W_t = I_t / (D / 2).  tau = Mx / W_t is the outer-surface value.
  * transverse shear (optional, on by default): the thin-walled shear flow of Qy, Qz on the median
    line, q(s) = q0 - int t (Qz z / I_y + Qy y / I_z) ds, cut where symmetry makes q vanish; added as
    q / t.  It is zero at the corners' symmetric counterparts and peaks at the mid-side points.

Torsion constant accuracy (a = 35 mm, sharp corners, checked against a finite-difference Prandtl
stress-function solution, Richardson-extrapolated, see test_section.py): Bredt's t (a - t)^3 is 1.3 %
(t = 1 mm), 6.4 % (t = 4 mm) and 10.8 % (t = 6 mm) below the true value; the refined formula is
1.2 %, 4.3 % and 5.7 % below (the residual is the stiffness of the sharp inner corners), and its
outer-surface shear stress at the mid-side matches the finite-difference one within 0.5 %, where
Bredt's T / (2 A_m t) is 6 % (t = 1 mm) to 33 % (t = 6 mm) low.  At a sharp outer corner the exact torsional
shear vanishes; the corner points use the adjacent wall value (real tubes have rounded corners).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from flexrobot_common.errors import UserError

#: Order of the section loads in `stresses`/`stress_matrices` (matches SimResult.section_load_names).
LOAD_NAMES = ("N", "Qy", "Qz", "Mx", "My", "Mz")
TORSION_MODELS = ("refined", "bredt")
POINT_SETS = ("corners", "corners+midsides")


class StressPoint(NamedTuple):
    """A stress recovery point on the outer surface: name and local (y, z) position in m."""

    name: str
    y_m: float
    z_m: float


# plausible tube sizes: below a 10 um foil or above 10 m is a unit slip, and K_el, M_el lose their digits
SIZE_MIN_M, SIZE_MAX_M = 1.0e-5, 10.0


def _check_size(field: str, value: float) -> None:
    """Sizes must be finite positive numbers (bool is not a size) within [SIZE_MIN_M, SIZE_MAX_M]."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise UserError(f"section.{field} = {value!r} must be a number in m")
    if not math.isfinite(value) or value <= 0.0:
        raise UserError(f"section.{field} = {value!r} m must be a finite positive size")
    if not SIZE_MIN_M <= value <= SIZE_MAX_M:
        raise UserError(f"section.{field} = {value:g} m is outside the plausible [{SIZE_MIN_M:g}, {SIZE_MAX_M:g}] m "
                        f"(a typo or a unit slip? sizes are in m)")


def _check_choice(field: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise UserError(f"section.{field} = {value!r} is not one of {', '.join(allowed)}")


class Section:
    """Common interface of the profiles; subclasses define the geometry (the properties declared
    here), the refined torsion model and the transverse shear flow."""

    profile: str
    t_m: float
    torsion: str
    points: str

    # -- the geometry of each profile (properties of the subclasses) ----------------------------
    area_m2: float
    I_y_m4: float
    I_z_m4: float
    A_m_m2: float                         # area enclosed by the wall's median line (Bredt)
    perimeter_median_m: float             # length of the wall's median line
    stress_points: tuple[StressPoint, ...]

    # -- torsion ----------------------------------------------------------------------------------
    @property
    def I_t_bredt_m4(self) -> float:
        """Bredt's thin-walled torsion constant 4 A_m^2 t / p (Bredt's second formula)."""
        return 4.0 * self.A_m_m2**2 * self.t_m / self.perimeter_median_m

    @property
    def I_t_m4(self) -> float:
        """Torsion constant I_t (the paper's I_D) of the selected torsion model."""
        return self.I_t_bredt_m4 if self.torsion == "bredt" else self._I_t_refined_m4()

    @property
    def W_t_m3(self) -> float:
        """Torsional section modulus: tau = Mx / W_t at the stress points (torsion part); Bredt's
        first formula 2 A_m t for torsion="bredt"."""
        return 2.0 * self.A_m_m2 * self.t_m if self.torsion == "bredt" else self._W_t_refined_m3()

    def _I_t_refined_m4(self) -> float:
        raise NotImplementedError

    def _W_t_refined_m3(self) -> float:
        raise NotImplementedError

    def mass_per_length(self, density_kg_m3: float) -> float:
        """Mass per unit length rho A in kg/m."""
        return float(density_kg_m3) * self.area_m2

    @property
    def point_names(self) -> list[str]:
        return [p.name for p in self.stress_points]

    def _shear_flow_per_load(self) -> tuple[np.ndarray, np.ndarray]:
        """Thin-walled transverse shear flow (N/m) at each point per unit Qy and per unit Qz."""
        raise NotImplementedError

    # -- stress recovery ------------------------------------------------------------------------
    @cached_property
    def _matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pts = self.stress_points
        y = np.array([p.y_m for p in pts])
        z = np.array([p.z_m for p in pts])
        n = len(pts)
        c_sigma = np.zeros((6, n))
        c_sigma[0] = 1.0 / self.area_m2
        c_sigma[4] = z / self.I_y_m4
        c_sigma[5] = -y / self.I_z_m4
        c_torsion = np.zeros((6, n))
        c_torsion[3] = 1.0 / self.W_t_m3
        c_shear = np.zeros((6, n))
        q_y, q_z = self._shear_flow_per_load()
        c_shear[1] = q_y / self.t_m
        c_shear[2] = q_z / self.t_m
        for c in (c_sigma, c_torsion, c_shear):
            c.setflags(write=False)
        return c_sigma, c_torsion, c_shear

    def stress_matrices(self, *, transverse_shear: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(C_sigma, C_tau), each (6, n_points): sigma = loads @ C_sigma, tau = loads @ C_tau.

        `loads` has the columns LOAD_NAMES = (N, Qy, Qz, Mx, My, Mz) in N and N m.
        """
        c_sigma, c_torsion, c_shear = self._matrices
        return c_sigma, (c_torsion + c_shear) if transverse_shear else c_torsion

    def stresses(self, N, Qy, Qz, Mx, My, Mz, *, transverse_shear: bool = True):
        """Normal and shear stress (Pa) at the stress points, vectorised over leading axes.

        Inputs broadcast to a common shape S (e.g. (n,)); returns (sigma_pa, tau_pa), each S + (n_points,).
        sigma = N/A + My z/I_y - Mz y/I_z; tau = Mx/W_t (+ q_Q/t with transverse_shear). See module doc.
        """
        loads = np.stack(np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (N, Qy, Qz, Mx, My, Mz))),
                         axis=-1)
        return self.stresses_of_loads(loads, transverse_shear=transverse_shear)

    def stresses_of_loads(self, loads, *, transverse_shear: bool = True):
        """stresses() for loads (..., 6) whose columns are LOAD_NAMES (N, Qy, Qz, Mx, My, Mz):
        (sigma_pa, tau_pa), each (..., n_points)."""
        c_sigma, c_tau = self.stress_matrices(transverse_shear=transverse_shear)
        return loads @ c_sigma, loads @ c_tau

    def to_spec(self) -> dict:
        """The YAML mapping `make_section` accepts (inverse of make_section)."""
        d = asdict(self)
        out = {"profile": self.profile}
        for key, value in d.items():
            out[key[:-2] if key.endswith("_m") else key] = value
        return out


def _rect_points(b: float, h: float, points: str) -> tuple[StressPoint, ...]:
    # corners counter-clockwise from the (+y, +z) quadrant; mid-sides: right, top, left, bottom
    pts = [StressPoint("c1", b / 2, h / 2), StressPoint("c2", -b / 2, h / 2),
           StressPoint("c3", -b / 2, -h / 2), StressPoint("c4", b / 2, -h / 2)]
    if points == "corners+midsides":
        pts += [StressPoint("m1", b / 2, 0.0), StressPoint("m2", 0.0, h / 2),
                StressPoint("m3", -b / 2, 0.0), StressPoint("m4", 0.0, -h / 2)]
    return tuple(pts)


class _RectangularTube(Section):
    """Shared implementation of the hollow rectangle (sharp corners); b along y, h along z."""

    def _bh(self) -> tuple[float, float]:
        raise NotImplementedError

    @property
    def area_m2(self) -> float:
        b, h = self._bh()
        t = self.t_m
        return b * h - (b - 2 * t) * (h - 2 * t)

    @property
    def I_y_m4(self) -> float:
        b, h = self._bh()
        t = self.t_m
        return (b * h**3 - (b - 2 * t) * (h - 2 * t) ** 3) / 12.0

    @property
    def I_z_m4(self) -> float:
        b, h = self._bh()
        t = self.t_m
        return (h * b**3 - (h - 2 * t) * (b - 2 * t) ** 3) / 12.0

    @property
    def A_m_m2(self) -> float:
        b, h = self._bh()
        return (b - self.t_m) * (h - self.t_m)

    @property
    def perimeter_median_m(self) -> float:
        b, h = self._bh()
        return 2.0 * ((b - self.t_m) + (h - self.t_m))

    def _I_t_refined_m4(self) -> float:
        # EN 10210-2 / 10219-2 (R_c = 0): Bredt plus the open-wall St-Venant part p t^3 / 3
        return self.I_t_bredt_m4 + self.perimeter_median_m * self.t_m**3 / 3.0

    def _W_t_refined_m3(self) -> float:
        t = self.t_m
        return self.I_t_m4 / (t + 2.0 * self.A_m_m2 / self.perimeter_median_m)

    @property
    def stress_points(self) -> tuple[StressPoint, ...]:
        b, h = self._bh()
        return _rect_points(b, h, self.points)

    def _shear_flow_per_load(self) -> tuple[np.ndarray, np.ndarray]:
        b, h = self._bh()
        t = self.t_m
        bm, hm = b - t, h - t
        q_y, q_z = [], []
        for p in self.stress_points:
            # snap the outer point to the median line (corners to median corners)
            y = math.copysign(bm / 2, p.y_m) if abs(p.y_m) == b / 2 else p.y_m
            z = math.copysign(hm / 2, p.z_m) if abs(p.z_m) == h / 2 else p.z_m
            on_web = abs(y) == bm / 2
            on_flange = abs(z) == hm / 2
            # per unit Qz: zero at the flange mid-points, ccw-signed (see module doc)
            if on_web:
                qz = math.copysign(1.0, y) * t / self.I_y_m4 * (hm * bm / 4 + (hm**2 / 4 - z**2) / 2)
            else:
                qz = t * hm * y / (2 * self.I_y_m4)
            # per unit Qy: zero at the web mid-points
            if on_flange:
                qy = -math.copysign(1.0, z) * t / self.I_z_m4 * (bm * hm / 4 + (bm**2 / 4 - y**2) / 2)
            else:
                qy = -t * bm * z / (2 * self.I_z_m4)
            assert on_web or on_flange
            q_y.append(qy)
            q_z.append(qz)
        return np.array(q_y), np.array(q_z)


@dataclass(frozen=True)
class HollowSquare(_RectangularTube):
    """Square tube: outer edge a, wall t (m)."""

    a_m: float
    t_m: float
    torsion: str = "refined"
    points: str = "corners"
    profile = "hollow_square"

    def __post_init__(self):
        _check_size("a", self.a_m)
        _check_size("t", self.t_m)
        if self.t_m >= self.a_m / 2:
            raise UserError(f"section.t = {self.t_m:g} m must be below half the edge a/2 = {self.a_m / 2:g} m")
        _check_choice("torsion", self.torsion, TORSION_MODELS)
        _check_choice("points", self.points, POINT_SETS)

    def _bh(self) -> tuple[float, float]:
        return self.a_m, self.a_m


@dataclass(frozen=True)
class HollowRectangle(_RectangularTube):
    """Rectangular tube: outer width b along local y, height h along local z, wall t (m)."""

    b_m: float
    h_m: float
    t_m: float
    torsion: str = "refined"
    points: str = "corners"
    profile = "hollow_rectangle"

    def __post_init__(self):
        _check_size("b", self.b_m)
        _check_size("h", self.h_m)
        _check_size("t", self.t_m)
        half = min(self.b_m, self.h_m) / 2
        if self.t_m >= half:
            raise UserError(f"section.t = {self.t_m:g} m must be below half the smaller outer dimension "
                            f"min(b, h)/2 = {half:g} m")
        _check_choice("torsion", self.torsion, TORSION_MODELS)
        _check_choice("points", self.points, POINT_SETS)

    def _bh(self) -> tuple[float, float]:
        return self.b_m, self.h_m


@dataclass(frozen=True)
class HollowCircle(Section):
    """Circular tube: outer diameter d, wall t (m).  Stress points p0..p7 at 0, 45, ..., 315 deg
    from +y towards +z on the outer surface (every 45 deg catches the bending peak within
    cos(22.5 deg) = 92.4 % for any bending direction; use `n_points` for a finer ring)."""

    d_m: float
    t_m: float
    torsion: str = "refined"
    points: str = "ring"
    n_points: int = 8
    profile = "hollow_circle"

    def __post_init__(self):
        _check_size("d", self.d_m)
        _check_size("t", self.t_m)
        if self.t_m >= self.d_m / 2:
            raise UserError(f"section.t = {self.t_m:g} m must be below the outer radius d/2 = {self.d_m / 2:g} m")
        _check_choice("torsion", self.torsion, TORSION_MODELS)
        _check_choice("points", self.points, ("ring",))
        if isinstance(self.n_points, bool) or not isinstance(self.n_points, int) or self.n_points < 1:
            raise UserError(f"section.n_points = {self.n_points!r} must be a positive integer")

    @property
    def _d_in(self) -> float:
        return self.d_m - 2 * self.t_m

    @property
    def _r_m(self) -> float:
        return (self.d_m - self.t_m) / 2

    @property
    def area_m2(self) -> float:
        return math.pi / 4 * (self.d_m**2 - self._d_in**2)

    @property
    def I_y_m4(self) -> float:
        return math.pi / 64 * (self.d_m**4 - self._d_in**4)

    @property
    def I_z_m4(self) -> float:
        return self.I_y_m4

    @property
    def A_m_m2(self) -> float:
        return math.pi * self._r_m**2

    @property
    def perimeter_median_m(self) -> float:
        return 2 * math.pi * self._r_m

    def _I_t_refined_m4(self) -> float:
        return math.pi / 32 * (self.d_m**4 - self._d_in**4)  # exact polar moment of the annulus

    def _W_t_refined_m3(self) -> float:
        return self.I_t_m4 / (self.d_m / 2)

    @property
    def stress_points(self) -> tuple[StressPoint, ...]:
        r = self.d_m / 2
        step = 360.0 / self.n_points
        return tuple(StressPoint(f"p{k}", r * math.cos(math.radians(k * step)), r * math.sin(math.radians(k * step)))
                     for k in range(self.n_points))

    def _shear_flow_per_load(self) -> tuple[np.ndarray, np.ndarray]:
        # thin-walled ring: q(theta) = t r_m^2 (Qz cos theta - Qy sin theta) / I, ccw-signed
        theta = np.radians(np.arange(self.n_points) * 360.0 / self.n_points)
        k = self.t_m * self._r_m**2 / self.I_y_m4
        return -k * np.sin(theta), k * np.cos(theta)


_PROFILES: dict[str, tuple[type[Section], tuple[str, ...], tuple[str, ...]]] = {
    # profile: (class, required keys, optional keys); YAML key x maps to field x_m for sizes
    "hollow_square": (HollowSquare, ("a", "t"), ("torsion", "points")),
    "hollow_rectangle": (HollowRectangle, ("b", "h", "t"), ("torsion", "points")),
    "hollow_circle": (HollowCircle, ("d", "t"), ("torsion", "points", "n_points")),
}


def _yaml_number(value):
    """YAML 1.1 reads 1e-3 (no dot) as a string: take it as the number it spells."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def make_section(spec: dict, where: str = "section") -> Section:
    """Build a profile from its YAML mapping, e.g. {profile: hollow_square, a: 0.035, t: 0.004}.

    Optional keys: torsion (refined | bredt), points (corners | corners+midsides; circle: ring),
    n_points (circle).  `where` is the key path used in error messages (e.g. "links.1.section").
    """
    if not isinstance(spec, dict):
        raise UserError(f"{where} must be a mapping with a 'profile' key, got {spec!r}")
    if "profile" not in spec:
        raise UserError(f"{where}.profile is missing (one of {', '.join(_PROFILES)})")
    profile = spec["profile"]
    if profile not in _PROFILES:
        raise UserError(f"{where}.profile = {profile!r} is not one of {', '.join(_PROFILES)}")
    cls, required, optional = _PROFILES[profile]
    for key in spec:
        if key != "profile" and key not in required and key not in optional:
            raise UserError(f"{where}.{key} is not a key of profile {profile} "
                            f"(allowed: {', '.join(required + optional)})")
    for key in required:
        if key not in spec:
            raise UserError(f"{where}.{key} is missing for profile {profile}")
    kwargs = {f"{k}_m": _yaml_number(spec[k]) for k in required}
    kwargs.update({k: spec[k] for k in optional if k in spec})
    try:
        return cls(**kwargs)
    except UserError as exc:
        msg = str(exc)
        if msg.startswith("section.") and where != "section":
            msg = where + msg[len("section"):]
        raise UserError(msg) from None
