"""Elastic link integrals: the constant shape-function tables of one Euler-Bernoulli beam.

The link is a straight beam along its root frame's x axis (paper section 2.2, Fig. 1), root clamped
in the joint frame, with Ritz series v = psi_v^T q_v (local y), w = psi_w^T q_w (local z) and
theta = psi_t^T q_t (torsion about x); the link's elastic coordinates are ordered (q_v, q_w, q_t).

Everything that only depends on the geometry is computed once here:
- K_el, eq. (2) (with G I_t theta' theta'^T for torsion: the paper's theta'' is a typo), exactly by
  Gauss quadrature of high order;
- the slice table used by the equations of motion: Gauss stations xi_k with slice masses
  m_k = rho A w_k and slice inertias rho w_k (I_p, I_y, I_z) (the bending rotary inertia rho I_y,z is
  left out by default, as in Euler-Bernoulli theory), the matrices G_k mapping q_e to the slice
  displacement (v, w), Phi_k mapping q_e to the slice rotation (theta, -w', v') of eq. (1), and the
  foreshortening matrix H_k = int_0^xi_k (psi_v' psi_v'^T + psi_w' psi_w'^T) d eta;
- the same quantities at the tip (where the next joint is attached) and at the root (stress
  recovery from the curvature).

Geometric stiffening: the axially rigid beam's slice moves axially by u = -1/2 q_e^T H(xi) q_e
(foreshortening of the bent centre line).  Keeping this second-order term in the slice position
makes every axial force - centrifugal, gravity, the inertia of the following bodies - act on
the bending stiffness exactly as K_geo = int N(xi) (v' v'^T + w' w'^T) dxi does, consistently with
the kinetic and potential energy (so the model stays conservative).  Without it (``stiffening``
off, H = 0) the model is the linear floating-frame model that diverges when a beam spins faster than
its first bending frequency.
"""

from dataclasses import dataclass

import numpy as np

from . import shape_functions as sf

_EXACT_POINTS = 48     # Gauss points for the constant integrals (exact for poly degree <= 95)


@dataclass(frozen=True)
class LinkTables:
    """Precomputed tables of one elastic link; ne = n_v + n_w + n_t."""

    L_m: float
    n_v: int
    n_w: int
    n_t: int
    mass_kg: float
    EA_n: float
    EI_y: float
    EI_z: float
    GI_t: float
    K_el: np.ndarray          # (ne, ne) eq. (2)
    M_el: np.ndarray          # (ne, ne) clamped-root elastic mass matrix (modal data, damping)
    beta_s: float             # stiffness-proportional damping coefficient, D_el = beta K_el
    xi: np.ndarray            # (np,) slice stations
    m: np.ndarray             # (np,) slice masses
    I: np.ndarray             # (np, 3) slice inertias about the slice axes (x, y, z)
    G: np.ndarray             # (np, 2, ne) (v, w) = G q_e
    Phi: np.ndarray           # (np, 3, ne) (theta, -w', v') = Phi q_e
    H: np.ndarray             # (np, ne, ne) foreshortening, u = -1/2 q^T H q (zeros when stiffening is off)
    tip_G: np.ndarray         # (2, ne)
    tip_Phi: np.ndarray       # (3, ne)
    tip_H: np.ndarray         # (ne, ne)
    root_curv: np.ndarray     # (5, ne) rows v''(0), w''(0), theta'(0), v'''(0), w'''(0)

    @property
    def ne(self) -> int:
        return self.n_v + self.n_w + self.n_t

    def first_bending_rad_s(self) -> float:
        """Lowest eigenfrequency of the clamped link's bending-torsion problem (rad/s)."""
        return float(np.sqrt(clamped_eigenvalues(self)[0]))


def clamped_eigenvalues(t: "LinkTables") -> np.ndarray:
    """Eigenvalues omega^2 (rad^2/s^2, ascending) of the link clamped at the root, no tip mass."""
    from scipy.linalg import eigh

    return eigh(t.K_el, t.M_el, eigvals_only=True)


def _blocks(n_v, n_w, n_t):
    sv = slice(0, n_v)
    sw = slice(n_v, n_v + n_w)
    st = slice(n_v + n_w, n_v + n_w + n_t)
    return sv, sw, st


def build_link_tables(*, L_m: float, area_m2: float, I_y_m4: float, I_z_m4: float, I_t_m4: float,
                      E_pa: float, G_pa: float, density_kg_m3: float, n_v: int, n_w: int, n_t: int,
                      kind: str = "poly", n_quad: int | None = None, stiffening: bool = True,
                      rotary_inertia: bool = False, damping_ratio: float = 0.0) -> LinkTables:
    """Tables of a link (see module doc).  n_quad: slice stations (default max(n) + 3 for polynomials,
    2 max(n) + 4 for eigenfunctions)."""
    ne = n_v + n_w + n_t
    sv, sw, st = _blocks(n_v, n_w, n_t)
    rho, A = density_kg_m3, area_m2
    I_p = I_y_m4 + I_z_m4

    # constant integrals, exact for polynomial bases
    x, wq = sf.gauss_points(_EXACT_POINTS, 0.0, L_m)
    bv = sf.bending(kind, n_v, x, L_m)
    bw = sf.bending(kind, n_w, x, L_m)
    tt = sf.torsion(kind, n_t, x, L_m)
    K = np.zeros((ne, ne))
    K[sv, sv] = E_pa * I_z_m4 * np.einsum("q,qi,qj->ij", wq, bv[2], bv[2])
    K[sw, sw] = E_pa * I_y_m4 * np.einsum("q,qi,qj->ij", wq, bw[2], bw[2])
    K[st, st] = G_pa * I_t_m4 * np.einsum("q,qi,qj->ij", wq, tt[1], tt[1])
    Mc = np.zeros((ne, ne))
    Mc[sv, sv] = rho * A * np.einsum("q,qi,qj->ij", wq, bv[0], bv[0])
    Mc[sw, sw] = rho * A * np.einsum("q,qi,qj->ij", wq, bw[0], bw[0])
    Mc[st, st] = rho * I_p * np.einsum("q,qi,qj->ij", wq, tt[0], tt[0])
    if rotary_inertia:
        Mc[sv, sv] += rho * I_z_m4 * np.einsum("q,qi,qj->ij", wq, bv[1], bv[1])
        Mc[sw, sw] += rho * I_y_m4 * np.einsum("q,qi,qj->ij", wq, bw[1], bw[1])

    # slice table for the equations of motion
    # polynomials: n + 3 stations integrate the mass terms (degree <= 2n + 2) exactly; the
    # transcendental eigenfunctions need about twice as many for the same accuracy
    nmax = max(n_v, n_w, n_t, 1)
    nq = n_quad if n_quad is not None else (nmax + 3 if kind == "poly" else 2 * nmax + 4)
    xk, wk = sf.gauss_points(nq, 0.0, L_m)

    def tables_at(xs):
        bvk = sf.bending(kind, n_v, xs, L_m)
        bwk = sf.bending(kind, n_w, xs, L_m)
        ttk = sf.torsion(kind, n_t, xs, L_m)
        G = np.zeros((xs.size, 2, ne))
        G[:, 0, sv] = bvk[0]
        G[:, 1, sw] = bwk[0]
        Phi = np.zeros((xs.size, 3, ne))
        Phi[:, 0, st] = ttk[0]
        Phi[:, 1, sw] = -bwk[1]
        Phi[:, 2, sv] = bvk[1]
        H = np.zeros((xs.size, ne, ne))
        if stiffening:
            for i, xe in enumerate(xs):
                y, wy = sf.gauss_points(_EXACT_POINTS // 2, 0.0, float(xe))
                dv = sf.bending(kind, n_v, y, L_m)[1]
                dw = sf.bending(kind, n_w, y, L_m)[1]
                H[i][sv, sv] = np.einsum("q,qi,qj->ij", wy, dv, dv)
                H[i][sw, sw] = np.einsum("q,qi,qj->ij", wy, dw, dw)
        return G, Phi, H, bvk, bwk, ttk

    G, Phi, H, *_ = tables_at(xk)
    I_slice = np.zeros((nq, 3))
    I_slice[:, 0] = rho * I_p * wk
    if rotary_inertia:
        I_slice[:, 1] = rho * I_y_m4 * wk
        I_slice[:, 2] = rho * I_z_m4 * wk
    tG, tPhi, tH, *_ = tables_at(np.array([L_m]))
    _, _, _, bv0, bw0, tt0 = tables_at(np.array([0.0]))
    root = np.zeros((5, ne))
    root[0, sv] = bv0[2, 0]
    root[1, sw] = bw0[2, 0]
    root[2, st] = tt0[1, 0]
    root[3, sv] = bv0[3, 0]
    root[4, sw] = bw0[3, 0]

    tables = dict(L_m=float(L_m), n_v=n_v, n_w=n_w, n_t=n_t, mass_kg=float(rho * A * L_m),
                  EA_n=float(E_pa * A), EI_y=float(E_pa * I_y_m4), EI_z=float(E_pa * I_z_m4),
                  GI_t=float(G_pa * I_t_m4), K_el=K, M_el=Mc, xi=xk, m=rho * A * wk, I=I_slice,
                  G=G, Phi=Phi, H=H, tip_G=tG[0], tip_Phi=tPhi[0], tip_H=tH[0], root_curv=root)
    beta = 0.0
    if damping_ratio > 0.0 and ne > 0:
        w1 = float(np.sqrt(clamped_eigenvalues(LinkTables(beta_s=0.0, **tables))[0]))
        beta = 2.0 * damping_ratio / w1    # zeta = beta omega / 2 at the link's first clamped mode
    return LinkTables(beta_s=beta, **tables)
