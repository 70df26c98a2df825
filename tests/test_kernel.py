"""Kernel (spec §2, Appendix B4): normalisation, derivative, tables."""

import numpy as np
import pytest

from corehelp import core


def _gauss(f, a, b, n=20):
    xg, wg = np.polynomial.legendre.leggauss(n)
    xm = 0.5 * (b - a) * xg + 0.5 * (a + b)
    return 0.5 * (b - a) * np.sum(wg * f(xm))


# Validation V1 (README)
def test_kernel_normalised_to_one():
    k = core()

    def integrand(u):
        w, _ = k.sc_kernel(u)
        return 4 * np.pi * u**2 * w

    # W is a polynomial on [0,1] and [1,2]: Gauss-Legendre is exact there
    total = _gauss(integrand, 0.0, 1.0) + _gauss(integrand, 1.0, 2.0)
    assert abs(total - 1.0) < 1e-6


def test_kernel_vanishes_outside_support():
    w, dw = core().sc_kernel(np.array([2.0, 2.5, 10.0]))
    assert np.all(w == 0) and np.all(dw == 0)


# Validation V2 (README)
def test_dw_is_derivative_over_u():
    k = core()
    u = np.linspace(0.05, 1.95, 191)
    u = u[np.abs(u - 1.0) > 1e-3]
    eps = 1e-6
    wp, _ = k.sc_kernel(u + eps)
    wm, _ = k.sc_kernel(u - eps)
    _, dw = k.sc_kernel(u)
    fd = (wp - wm) / (2 * eps) / u
    assert np.max(np.abs(fd - dw)) < 1e-7


def test_tables_check_values():
    wt, dwt, ctab = core().sc_tables(100000)
    assert ctab == pytest.approx(24999.75)
    assert wt[0] == pytest.approx(1 / np.pi, rel=1e-12)
    # s_1 = 1e-15 (spec §2), so u = 3e-8 and DW differs from -3/pi by 2.25 u/pi
    assert dwt[0] == pytest.approx(-3 / np.pi, rel=1e-7)
    assert wt[-1] == 0.0 and dwt[-1] == 0.0
