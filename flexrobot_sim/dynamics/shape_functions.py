"""Ritz shape functions of a clamped-free beam (paper section 2.2, eq. (1)).

Each family returns the functions and their first three derivatives with respect to the axial
coordinate xi in [0, L], all satisfying the geometric boundary conditions of the clamped root
(bending: psi(0) = psi'(0) = 0; torsion: theta(0) = 0).

Families (``kind``):
- ``"poly"`` (default): bending psi_k = (xi/L)^(k+1), torsion theta_k = (xi/L)^k, k = 1..n.  Complete,
  exact for the static tip force/moment (k = 1, 2) and the uniform distributed load (k <= 3), and
  free of imposed end conditions, so tip masses (next joint, payload) are represented well; the
  mass matrix gets ill-conditioned beyond n ~ 8, and higher beam modes converge slowly.
- ``"eigen"``: the clamped-free beam eigenfunctions cosh - cos - s_k (sinh - sin) with
  1 + cos(beta L) cosh(beta L) = 0, torsion sin((2k-1) pi xi / (2L)).  Orthogonal, so the first n
  free-beam modes are exact with n functions, but they impose zero tip moment/shear, which converges
  slowly with tip masses.  Both are normalised to a unit tip value (psi_k(L) = 1, so bending Ritz
  coordinates are tip displacements in m, torsion ones tip angles in rad).
"""

import functools
import math
from functools import cache

import numpy as np
from scipy.optimize import brentq

KINDS = ("poly", "eigen")


@cache
def clamped_free_beta_L(n: int) -> tuple[float, ...]:
    """First n roots beta_k L of the clamped-free frequency equation 1 + cos x cosh x = 0."""
    roots = []
    for k in range(1, n + 1):
        guess = (2 * k - 1) * math.pi / 2
        roots.append(brentq(lambda x: math.cos(x) + 1.0 / math.cosh(x), guess - 0.6, guess + 0.6, xtol=1e-15))
    return tuple(roots)


def bending(kind: str, n: int, xi, L: float) -> np.ndarray:
    """Bending functions: array (4, len(xi), n) of psi, psi', psi'', psi''' at the stations xi."""
    x = np.asarray(xi, dtype=float) / L
    out = np.zeros((4, x.size, n))
    if kind == "poly":
        for k in range(1, n + 1):
            p = k + 1
            out[0, :, k - 1] = x**p
            out[1, :, k - 1] = p * x ** (p - 1) / L
            out[2, :, k - 1] = p * (p - 1) * x ** (p - 2) / L**2
            out[3, :, k - 1] = p * (p - 1) * (p - 2) * x ** (p - 3) / L**3 if p >= 3 else 0.0
        return out
    if kind == "eigen":
        for k, bl in enumerate(clamped_free_beta_L(n)):
            # s = (cosh + cos)/(sinh + sin); evaluate cosh - s sinh stably as a sum of decaying exponentials
            s = (math.cosh(bl) + math.cos(bl)) / (math.sinh(bl) + math.sin(bl))
            one_minus_s = (math.sin(bl) - math.cos(bl) - math.exp(-bl)) / (math.sinh(bl) + math.sin(bl))
            u = bl * x
            ep, em = np.exp(u - bl), np.exp(-u)
            # cosh u - s sinh u = 0.5 [(1-s) e^u + (1+s) e^-u]; d/du flips the sign of the e^-u part
            hyp = [0.5 * (one_minus_s * math.exp(bl) * ep + (1 + s) * em),
                   0.5 * (one_minus_s * math.exp(bl) * ep - (1 + s) * em)]
            trig = [-np.cos(u) + s * np.sin(u), np.sin(u) + s * np.cos(u),
                    np.cos(u) - s * np.sin(u), -np.sin(u) - s * np.cos(u)]
            tip = 0.5 * (one_minus_s * math.exp(bl) + (1 + s) * math.exp(-bl)) - math.cos(bl) + s * math.sin(bl)
            for d in range(4):
                out[d, :, k] = (hyp[d % 2] + trig[d]) * (bl / L) ** d / tip
        return out
    raise ValueError(f"unknown shape function kind {kind!r} (one of {', '.join(KINDS)})")


def torsion(kind: str, n: int, xi, L: float) -> np.ndarray:
    """Torsion functions: array (2, len(xi), n) of theta and theta' at the stations xi."""
    x = np.asarray(xi, dtype=float) / L
    out = np.zeros((2, x.size, n))
    for k in range(1, n + 1):
        if kind == "poly":
            out[0, :, k - 1] = x**k
            out[1, :, k - 1] = k * x ** (k - 1) / L
        elif kind == "eigen":
            c = (2 * k - 1) * math.pi / 2
            sign = (-1) ** (k + 1)       # sin(c) at the tip, to normalise theta_k(L) = 1
            out[0, :, k - 1] = np.sin(c * x) / sign
            out[1, :, k - 1] = c / L * np.cos(c * x) / sign
        else:
            raise ValueError(f"unknown shape function kind {kind!r} (one of {', '.join(KINDS)})")
    return out


@functools.lru_cache(maxsize=64)
def _legendre_gauss(n: int) -> tuple[np.ndarray, np.ndarray]:
    """numpy's leggauss(n), once per n (a study builds the same tables for every configuration)."""
    x, w = np.polynomial.legendre.leggauss(n)
    x.flags.writeable = w.flags.writeable = False
    return x, w


def gauss_points(n: int, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre stations and weights on [a, b] (exact for polynomials of degree 2n - 1)."""
    x, w = _legendre_gauss(int(n))
    return 0.5 * (b - a) * x + 0.5 * (b + a), 0.5 * (b - a) * w
