"""An independent numpy evaluation of StarCrash's SPH sums (spec §2, §4, §5), for value checks.

Written from the spec's closed forms, not from the Fortran loops: dense pair matrices instead
of gather-scatter over neighbour lists, the kernel from its piecewise polynomial. The core
must agree with it to round-off (the same sums in another order). Units: code units (G = 1).

The kernel is NKERNEL's (0 cubic spline, 1 Wendland C6, 2 Wendland C4).

Conventions (spec §5.0): r_ij = r_i - r_j, v_ij = v_i - v_j, w_ij = r_ij . v_ij; j is a
neighbour of i when r_ij < 2 h_i (self included); D_ij = W'(u)/u / h_i^5 with u = r_ij / h_i,
so that grad_i W(r_ij, h_i) = D_ij r_ij, and every sum uses the symmetrised
grad_i Wbar_ij = (D_ij + D_ji) r_ij / 2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def kernel_w(u: np.ndarray, nkernel: int = 0) -> np.ndarray:
    """W(u), u = r/h, of NKERNEL = 0 (the cubic spline of Rasio & Shapiro 1992, normalised with
    1/pi), 1 (Wendland C6) or 2 (Wendland C4); support u < 2 for all. The Wendland kernels in
    the form of Dehnen & Aly (2012, Table 1) with support radius H = 2h and q = r/H:
    C6 = 1365/(64 pi H^3) (1-q)^8 (1 + 8q + 25q^2 + 32q^3), C4 = 495/(32 pi H^3) (1-q)^6
    (1 + 6q + 35q^2/3); h = 1 here, so H^3 = 8."""
    u = np.asarray(u, dtype=float)
    if nkernel == 0:
        inner = 1.0 - 1.5 * u**2 + 0.75 * u**3
        outer = 0.25 * (2.0 - u) ** 3
        return np.where(u < 1.0, inner, np.where(u < 2.0, outer, 0.0)) / np.pi
    q = np.minimum(u / 2.0, 1.0)
    if nkernel == 1:
        return 1365.0 / (64.0 * np.pi * 8.0) * (1 - q) ** 8 * (1 + 8 * q + 25 * q**2 + 32 * q**3)
    if nkernel == 2:
        return 495.0 / (32.0 * np.pi * 8.0) * (1 - q) ** 6 * (1 + 6 * q + 35.0 / 3.0 * q**2)
    raise ValueError(f"NKERNEL = {nkernel}")


def kernel_dw(u: np.ndarray, nkernel: int = 0) -> np.ndarray:
    """DW(u) = W'(u)/u of kernel_w (finite at u = 0, zero for u >= 2): the spline's -3/pi at 0;
    the Wendland kernels from dW/dq = (dW/du) 2, so W'(u)/u = (dW/dq) / (4 q)."""
    u = np.asarray(u, dtype=float)
    if nkernel == 0:
        inner = -3.0 + 2.25 * u
        with np.errstate(divide="ignore", invalid="ignore"):
            outer = -0.75 * (2.0 - u) ** 2 / u
        return np.where(u < 1.0, inner, np.where(u < 2.0, outer, 0.0)) / np.pi
    q = np.minimum(u / 2.0, 1.0)
    if nkernel == 1:   # d/dq (1-q)^8 (1 + 8q + 25q^2 + 32q^3) = -22 q (1 + 7q + 16q^2) (1-q)^7
        dwdq_over_q = -22.0 * (1 + 7 * q + 16 * q**2) * (1 - q) ** 7
        return 1365.0 / (64.0 * np.pi * 8.0) * dwdq_over_q / 4.0
    if nkernel == 2:   # d/dq (1-q)^6 (1 + 6q + 35q^2/3) = -(56/3) q (1 + 5q) (1-q)^5
        dwdq_over_q = -56.0 / 3.0 * (1 + 5 * q) * (1 - q) ** 5
        return 495.0 / (32.0 * np.pi * 8.0) * dwdq_over_q / 4.0
    raise ValueError(f"NKERNEL = {nkernel}")


#: Dehnen & Aly (2012) eq. 19: (eps_100, alpha) of the Wendland density correction
#: rho -= eps m W(0, h), eps = eps_100 (N_H / 100)^-alpha, N_H = NNOPT (C6, C4).
SELF_BIAS = {1: (0.0116, 2.236), 2: (0.01342, 1.579)}


@dataclass
class Particles:
    """Positions x (n, 3), velocities v (n, 3), masses m, smoothing lengths h, entropies A."""

    x: np.ndarray
    v: np.ndarray
    m: np.ndarray
    h: np.ndarray
    a: np.ndarray


class SPHSums:
    """Every pair quantity of a particle set as dense (n, n) matrices, index [i, j]."""

    def __init__(self, p: Particles, gam: float, nkernel: int = 0, nnopt: int = 48) -> None:
        self.p, self.gam = p, gam
        self.rij = p.x[:, None, :] - p.x[None, :, :]
        self.vij = p.v[:, None, :] - p.v[None, :, :]
        self.r2 = np.sum(self.rij**2, axis=2)
        r = np.sqrt(self.r2)
        h = p.h
        # W(r_ij, h_i) / h_i^3 and D_ij; both vanish exactly where r_ij >= 2 h_i
        wi = kernel_w(r / h[:, None], nkernel) / h[:, None] ** 3
        self.d_i = kernel_dw(r / h[:, None], nkernel) / h[:, None] ** 5
        self.dbar = 0.5 * (self.d_i + self.d_i.T)
        self.rho = np.sum(p.m[None, :] * 0.5 * (wi + wi.T), axis=1)
        if nkernel in SELF_BIAS:
            eps100, alpha = SELF_BIAS[nkernel]
            eps = eps100 * (nnopt / 100.0) ** (-alpha)
            self.rho -= eps * p.m * kernel_w(np.zeros(1), nkernel)[0] / h**3
        self.por2 = p.a * self.rho ** (gam - 2.0)
        self.cs = np.sqrt(gam * p.a * self.rho ** (gam - 1.0))
        self.w = np.sum(self.rij * self.vij, axis=2)

    def divv(self) -> np.ndarray:
        """div v_i = (1/rho_i) sum_j m_j (v_j - v_i) . grad_i Wbar_ij (spec §5.1)."""
        return -np.sum(self.p.m[None, :] * self.dbar * self.w, axis=1) / self.rho

    def curlv(self) -> np.ndarray:
        """abs(curl v_i), curl v_i = (1/rho_i) sum_j m_j v_ij x grad_i Wbar_ij (spec §5.2)."""
        k = np.cross(self.vij, self.rij)
        c = np.sum((self.p.m[None, :] * self.dbar)[:, :, None] * k, axis=1) / self.rho[:, None]
        return np.sqrt(np.sum(c**2, axis=1))

    def balsara(self) -> np.ndarray:
        """Balsara (1995) f_i = |div v| / (|div v| + |curl v| + 1e-5 c_i / h_i) (spec §5.3)."""
        dv, cv = np.abs(self.divv()), self.curlv()
        return dv / (dv + cv + 1e-5 * self.cs / self.p.h)

    def hk_q(self, alpha: float, beta: float) -> np.ndarray:
        """Hernquist & Katz (1989) q_i, zero where div v >= 0 (spec §5.5)."""
        dv, h, rho = self.divv(), self.p.h, self.rho
        q = alpha * h * rho * self.cs * np.abs(dv) + beta * h**2 * rho * dv**2
        return np.where(dv < 0, q, 0.0)

    def pi_ij(self, nav: int, alpha: float, beta: float, eta2: float) -> np.ndarray:
        """The artificial viscosity Pi_ij of NAV = 0..3, zero for receding pairs (spec §5.3-5.5)."""
        n = len(self.p.m)
        if nav == 0:
            return np.zeros((n, n))
        hij = 0.5 * (self.p.h[:, None] + self.p.h[None, :])
        approaching = self.w < 0
        if nav == 1:
            f = self.balsara()
            mu = hij * self.w * (f[:, None] + f[None, :]) / (
                (self.cs[:, None] + self.cs[None, :]) * (self.r2 + eta2 * hij**2))
            pi = 0.5 * self.gam * (self.por2[:, None] + self.por2[None, :]) * (
                -alpha * mu + beta * mu**2)
        elif nav == 2:
            mu = self.w / (hij * (self.r2 / hij**2 + eta2))
            cij = np.sqrt(0.5 * (self.cs[:, None] ** 2 + self.cs[None, :] ** 2))
            rhoij = 0.5 * (self.rho[:, None] + self.rho[None, :])
            pi = (-alpha * mu * cij + beta * mu**2) / rhoij
        elif nav == 3:
            qr = self.hk_q(alpha, beta) / self.rho**2
            pi = qr[:, None] + qr[None, :]
        else:
            raise ValueError(f"NAV = {nav}")
        return np.where(approaching, pi, 0.0)

    def accelerations(self, pi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """a_i = -sum_j m_j (POR2_i + POR2_j + Pi_ij) grad_i Wbar_ij (spec §5.0), and the sum
        of the magnitudes of the terms per particle (the scale of its round-off)."""
        c = self.p.m[None, :] * (self.por2[:, None] + self.por2[None, :] + pi) * self.dbar
        terms = c[:, :, None] * self.rij
        return -np.sum(terms, axis=1), np.sum(np.abs(terms), axis=(1, 2))

    def entropy_rates(self, pi: np.ndarray) -> np.ndarray:
        """dA_i/dt = (G-1)/(2 rho_i^(G-1)) sum_j m_j Pi_ij v_ij . grad_i Wbar_ij (spec §5.0)."""
        s = np.sum(self.p.m[None, :] * pi * self.w * self.dbar, axis=1)
        return 0.5 * (self.gam - 1.0) * s / self.rho ** (self.gam - 1.0)


def kernel_g(u: np.ndarray, nkernel: int = 0) -> np.ndarray:
    """g(u) = 3 W(u) + u W'(u), dimensionless: dW(r, h)/dh = -g(r/h)/h^4."""
    return 3.0 * kernel_w(u, nkernel) + u * u * kernel_dw(u, nkernel)


class GradhSums(SPHSums):
    """The variational (grad-h, NGRADH = 1) quantities of module gradh from its equations, for
    given smoothing lengths h (the core's solution): gather-only densities rho_i = sum_j m_j
    W(r_ij, h_i) (Wendland self-correction included), the number density n_i, Omega_i, psi_i and
    the accelerations derived from the Lagrangian."""

    def __init__(self, p: Particles, gam: float, nkernel: int = 0, nnopt: int = 48) -> None:
        super().__init__(p, gam, nkernel, nnopt)
        h = p.h
        u = np.sqrt(self.r2) / h[:, None]
        w = kernel_w(u, nkernel) / h[:, None] ** 3
        dwdh = -kernel_g(u, nkernel) / h[:, None] ** 4
        self.n = np.sum(w, axis=1)
        self.dndh = np.sum(dwdh, axis=1)
        self.rho = np.sum(p.m[None, :] * w, axis=1)
        self.drhodh = np.sum(p.m[None, :] * dwdh, axis=1)
        if nkernel in SELF_BIAS:
            eps100, alpha = SELF_BIAS[nkernel]
            self_w = eps100 * (nnopt / 100.0) ** (-alpha) * kernel_w(np.zeros(1), nkernel)[0]
            self.rho -= self_w * p.m / h**3
            self.drhodh += 3.0 * self_w * p.m / h**4
        self.neighbour_number = 32.0 * np.pi / 3.0 * h**3 * self.n
        self.omega = 1.0 + h * self.dndh / (3.0 * self.n)
        self.psi = h / (3.0 * self.n * self.omega) * self.drhodh
        self.por2 = p.a * self.rho ** (gam - 2.0)
        self.cs = np.sqrt(gam * p.a * self.rho ** (gam - 1.0))

    def pressure_accelerations(self) -> tuple[np.ndarray, np.ndarray]:
        """a_i = -sum_j [(m_j - psi_i) POR2_i D_ij(h_i) + (m_j/m_i)(m_i - psi_j) POR2_j D_ji(h_j)]
        r_ij, and the sum of the magnitudes of the terms per particle."""
        m = self.p.m
        ci = (m[None, :] - self.psi[:, None]) * self.por2[:, None] * self.d_i
        cj = (m[None, :] / m[:, None]) * (m[:, None] - self.psi[None, :]) * self.por2[None, :] \
            * self.d_i.T
        terms = (ci + cj)[:, :, None] * self.rij
        return -np.sum(terms, axis=1), np.sum(np.abs(ci[:, :, None] * self.rij)
                                              + np.abs(cj[:, :, None] * self.rij), axis=(1, 2))

    def pi_ij(self, nav: int, alpha: float, beta: float, eta2: float,
              alpha_i: np.ndarray | None = None) -> np.ndarray:
        """Pi_ij of NAV = 0..3 as SPHSums, and NAV = 4: Monaghan's with alpha_ij = (alpha_i +
        alpha_j)/2 and beta alpha_ij/alpha."""
        if nav != 4:
            return super().pi_ij(nav, alpha, beta, eta2)
        assert alpha_i is not None
        hij = 0.5 * (self.p.h[:, None] + self.p.h[None, :])
        mu = self.w / (hij * (self.r2 / hij**2 + eta2))
        cij = np.sqrt(0.5 * (self.cs[:, None] ** 2 + self.cs[None, :] ** 2))
        rhoij = 0.5 * (self.rho[:, None] + self.rho[None, :])
        aij = 0.5 * (alpha_i[:, None] + alpha_i[None, :])
        pi = aij * (-mu * cij + beta / alpha * mu**2) / rhoij
        return np.where(self.w < 0, pi, 0.0)


def softened_potential_table(nkernel: int = 0, nq: int = 4001) -> tuple[np.ndarray, ...]:
    """The dimensionless potential of the kernel mass distribution, by adaptive quadrature
    (scipy), on nq points of 0 <= q <= 2: Phi(q) = -M(q)/q - 4 pi int_q^2 w(s) s ds and
    Phi'(q) = M(q)/q^2, M(q) = 4 pi int_0^q w(s) s^2 ds; phi(r, h) = Phi(r/h)/h (-1/r beyond 2h)."""
    from scipy.integrate import quad

    def w(s: float) -> float:
        return float(kernel_w(np.array([s]), nkernel)[0])

    qs = np.linspace(0.0, 2.0, nq)
    mass = np.array([quad(lambda s: 4 * np.pi * w(s) * s * s, 0, q,
                          points=[1.0] if q > 1 else None, epsabs=1e-14)[0] for q in qs])
    outer = np.array([quad(lambda s: 4 * np.pi * w(s) * s, q, 2,
                           points=[1.0] if q < 1 else None, epsabs=1e-14)[0] for q in qs])
    safe = np.where(qs > 0, qs, 1.0)
    phi = np.where(qs > 0, -mass / safe - outer, -outer[0])
    dphi = np.where(qs > 0, mass / safe**2, 0.0)
    return qs, phi, dphi


def _interp_cubic(q: np.ndarray, qs: np.ndarray, f: np.ndarray, df: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of f (derivative df) on the uniform grid qs."""
    dq = qs[1] - qs[0]
    k = np.clip((q / dq).astype(int), 0, len(qs) - 2)
    t = q / dq - k
    return ((2 * t**3 - 3 * t**2 + 1) * f[k] + (t**3 - 2 * t**2 + t) * dq * df[k]
            + (3 * t**2 - 2 * t**3) * f[k + 1] + (t**3 - t**2) * dq * df[k + 1])


def kernel_softened_gravity(x: np.ndarray, m: np.ndarray, h: np.ndarray, nkernel: int,
                            table: tuple[np.ndarray, ...], rows: int = 400
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Direct summation of the gravity of NGRADH = 1 (README "Gravity of NGRADH = 1") for the
    solved h: pot_i = sum_{j != i} m_j (phi(r_ij, h_i) + phi(r_ij, h_j))/2 and
    g_i = -(1/m_i) dW/dx_i with W = (1/2) sum m pot, h_i following the number-density
    constraint: the pair force plus the grad-h term (Price & Monaghan 2007)
    (1/m_k) sum_j [C_k D_kj(h_k) + C_j D_jk(h_j)] r_kj, C_i = (m_i/2) zeta_i h_i/(3 n_i Omega_i),
    zeta_i = sum_j m_j dphi(r_ij, h_i)/dh_i. In blocks of `rows` (O(n^2) work, O(rows n) memory)."""
    qs, phi_t, dphi_t = table
    n = len(m)

    def pair(r: np.ndarray, hh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.minimum(r / hh, 2.0)
        inside = r < 2.0 * hh
        safe = np.where(r > 0, r, 1.0)
        p = np.where(inside, _interp_cubic(q, qs, phi_t, dphi_t) / hh, -1.0 / safe)
        dp = np.where(inside, np.interp(q, qs, dphi_t) / hh**2, 1.0 / safe**2)
        dph = np.where(inside, -(_interp_cubic(q, qs, phi_t, dphi_t)
                                 + q * np.interp(q, qs, dphi_t)) / hh**2, 0.0)
        return p, dp, dph

    pot = np.zeros(n)
    g = np.zeros((n, 3))
    zeta = np.zeros(n)
    nd = np.zeros(n)
    dndh = np.zeros(n)
    blocks = [np.arange(s, min(s + rows, n)) for s in range(0, n, rows)]
    for b in blocks:
        rij = x[b, None, :] - x[None, :, :]
        r = np.sqrt(np.sum(rij**2, axis=2))
        notself = np.ones_like(r, dtype=bool)
        notself[np.arange(len(b)), b] = False
        pi_, dpi, dhi = pair(r, h[b, None])
        pj, dpj, _ = pair(r, h[None, :])
        pot[b] = np.sum(np.where(notself, m * 0.5 * (pi_ + pj), 0.0), axis=1)
        fr = np.where(notself, m * 0.5 * (dpi + dpj) / np.where(r > 0, r, 1.0), 0.0)
        g[b] = -np.einsum("ij,ijk->ik", fr, rij)
        zeta[b] = np.sum(np.where(notself, m * dhi, 0.0), axis=1)
        u = r / h[b, None]
        nd[b] = np.sum(kernel_w(u, nkernel), axis=1) / h[b] ** 3
        dndh[b] = -np.sum(kernel_g(u, nkernel), axis=1) / h[b] ** 4
    omega = 1.0 + h * dndh / (3.0 * nd)
    c = 0.5 * m * zeta * h / (3.0 * nd * omega)
    for b in blocks:
        rij = x[b, None, :] - x[None, :, :]
        r = np.sqrt(np.sum(rij**2, axis=2))
        d_own = kernel_dw(r / h[b, None], nkernel) / h[b, None] ** 5
        d_nbr = kernel_dw(r / h[None, :], nkernel) / h[None, :] ** 5
        coef = c[b, None] * d_own + c[None, :] * d_nbr
        g[b] += np.einsum("ij,ijk->ik", coef, rij) / m[b, None]
    return pot, g
