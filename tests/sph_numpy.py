"""An independent numpy evaluation of StarCrash's SPH sums (spec §2, §4, §5), for value checks.

Written from the spec's closed forms, not from the Fortran loops: dense pair matrices instead
of gather-scatter over neighbour lists, the kernel from its piecewise polynomial. The core
must agree with it to round-off (the same sums in another order). Units: code units (G = 1).

Conventions (spec §5.0): r_ij = r_i - r_j, v_ij = v_i - v_j, w_ij = r_ij . v_ij; j is a
neighbour of i when r_ij < 2 h_i (self included); D_ij = W'(u)/u / h_i^5 with u = r_ij / h_i,
so that grad_i W(r_ij, h_i) = D_ij r_ij, and every sum uses the symmetrised
grad_i Wbar_ij = (D_ij + D_ji) r_ij / 2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def kernel_w(u: np.ndarray) -> np.ndarray:
    """Cubic spline W(u) of Rasio & Shapiro (1992), support 2, normalised with 1/pi."""
    u = np.asarray(u, dtype=float)
    inner = 1.0 - 1.5 * u**2 + 0.75 * u**3
    outer = 0.25 * (2.0 - u) ** 3
    return np.where(u < 1.0, inner, np.where(u < 2.0, outer, 0.0)) / np.pi


def kernel_dw(u: np.ndarray) -> np.ndarray:
    """DW(u) = W'(u)/u of the cubic spline (-3/pi at u = 0, zero for u >= 2)."""
    u = np.asarray(u, dtype=float)
    inner = -3.0 + 2.25 * u
    with np.errstate(divide="ignore", invalid="ignore"):
        outer = -0.75 * (2.0 - u) ** 2 / u
    return np.where(u < 1.0, inner, np.where(u < 2.0, outer, 0.0)) / np.pi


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

    def __init__(self, p: Particles, gam: float) -> None:
        self.p, self.gam = p, gam
        self.rij = p.x[:, None, :] - p.x[None, :, :]
        self.vij = p.v[:, None, :] - p.v[None, :, :]
        self.r2 = np.sum(self.rij**2, axis=2)
        r = np.sqrt(self.r2)
        h = p.h
        # W(r_ij, h_i) / h_i^3 and D_ij; both vanish exactly where r_ij >= 2 h_i
        wi = kernel_w(r / h[:, None]) / h[:, None] ** 3
        self.d_i = kernel_dw(r / h[:, None]) / h[:, None] ** 5
        self.dbar = 0.5 * (self.d_i + self.d_i.T)
        self.rho = np.sum(p.m[None, :] * 0.5 * (wi + wi.T), axis=1)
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
