"""Kernels (spec §2, Appendix B4; NKERNEL 1, 2: Wendland C6, C4, Dehnen & Aly 2012):
normalisation, derivative, support, tables."""

import numpy as np
import pytest

from corehelp import core


def _gauss(f, a, b, n=20):
    xg, wg = np.polynomial.legendre.leggauss(n)
    xm = 0.5 * (b - a) * xg + 0.5 * (a + b)
    return 0.5 * (b - a) * np.sum(wg * f(xm))


KERNELS = [0, 1, 2]   # NKERNEL: cubic spline, Wendland C6, Wendland C4


# Validation V1 (README)
@pytest.mark.parametrize("nk", KERNELS)
def test_kernel_normalised_to_one(nk: int):
    k = core()

    def integrand(u):
        w, _ = k.sc_kernel(u, nk=nk)
        return 4 * np.pi * u**2 * w

    # W is a polynomial in u on [0,1] and [1,2] (the Wendland kernels: one of degree 11 on
    # [0, 2]): Gauss-Legendre with 20 points is exact there
    total = _gauss(integrand, 0.0, 1.0) + _gauss(integrand, 1.0, 2.0)
    assert abs(total - 1.0) < 1e-6


@pytest.mark.parametrize("nk", KERNELS)
def test_kernel_vanishes_outside_support(nk: int):
    w, dw = core().sc_kernel(np.array([2.0, 2.5, 10.0]), nk=nk)
    assert np.all(w == 0) and np.all(dw == 0)
    # positive, decreasing inside the support
    u = np.linspace(0.0, 1.999, 2000)
    w, dw = core().sc_kernel(u, nk=nk)
    assert np.all(w > 0) and np.all(dw < 0)


# Validation V2 (README)
@pytest.mark.parametrize("nk", KERNELS)
def test_dw_is_derivative_over_u(nk: int):
    k = core()
    u = np.linspace(0.05, 1.95, 191)
    u = u[np.abs(u - 1.0) > 1e-3]
    eps = 1e-6
    wp, _ = k.sc_kernel(u + eps, nk=nk)
    wm, _ = k.sc_kernel(u - eps, nk=nk)
    _, dw = k.sc_kernel(u, nk=nk)
    fd = (wp - wm) / (2 * eps) / u
    assert np.max(np.abs(fd - dw)) < 1e-7


def test_tables_check_values():
    wt, dwt, ctab = core().sc_tables(100000)
    assert ctab == pytest.approx(24999.75)
    assert wt[0] == pytest.approx(1 / np.pi, rel=1e-12)
    # s_1 = 1e-15 (spec §2), so u = 3e-8 and DW differs from -3/pi by 2.25 u/pi
    assert dwt[0] == pytest.approx(-3 / np.pi, rel=1e-7)
    assert wt[-1] == 0.0 and dwt[-1] == 0.0


@pytest.mark.parametrize("nk, w0", [(1, 1365 / (512 * np.pi)), (2, 495 / (256 * np.pi))])
def test_wendland_central_values(nk: int, w0: float):
    """W(0) = sigma / (2h)^3, Dehnen & Aly's (2012) sigma: 1365/(64 pi) (C6), 495/(32 pi) (C4)."""
    w, _ = core().sc_kernel(np.array([0.0]), nk=nk)
    assert w[0] == pytest.approx(w0, rel=1e-15)
