"""The equation of state of NEOS = 1 (ideal gas + radiation, fortran/eos.f90) and the energy
equation of NINTVAR = 2 (fortran/forces.f90 owner_gradh_pairs, fortran/integrator.f90).

* P(rho, T), u(rho, T) and Gamma_1 against values computed here from the textbook formulas
  (Kippenhahn, Weigert & Weiss 2012, sect. 13.2; Cox & Giuli eq. 9.110) with CODATA 2018
  constants in cgs, at 1e-10 relative (the issue's tolerance; the two evaluations differ only
  by the order of the floating-point operations, ~1e-15).
* The inversions T(rho, u), T(rho, P) and T(rho, s) round-trip over rho 1e-10..1e3 g/cm^3 and
  T 1e3..1e9 K (from gas- to radiation-dominated) to 1e-12, and never give a NaN: bad input
  (u <= 0, rho <= 0) gives -1, which the core turns into a stop naming the particle.
* The semi-discrete energy equation: sum m v.a_hydro + sum m du/dt = 0 to round-off, with and
  without AV, on a clumpy cloud of unequal masses (what makes NINTVAR = 2 conservative).
"""

from __future__ import annotations

import numpy as np
import pytest

from corehelp import core, load_particles, set_input
from test_gradh import _cloud

G = 6.67430e-8
K_B = 1.380649e-16
M_U = 1.66053906660e-24
SIGMA_SB = 5.670374419e-5
C_LIGHT = 2.99792458e10
A_RAD = 4.0 * SIGMA_SB / C_LIGHT
MSUN = 1.9891e33
RSUN = 6.9599e10


def _code_units(munit: float, runit: float) -> tuple[float, float]:
    """(density unit, pressure unit) [g/cm^3, erg/cm^3] of G = 1 code units."""
    return munit / runit**3, G * munit**2 / runit**4


def _grid() -> tuple[np.ndarray, np.ndarray]:
    rho_cgs, t_k = np.meshgrid(np.logspace(-10, 3, 27), np.logspace(3, 9, 25))
    return rho_cgs.ravel(), t_k.ravel()


# Validation V96 (README)
def test_gas_radiation_against_formulas() -> None:
    set_input(munit=MSUN, runit=RSUN)
    rho_cgs, t_k = _grid()
    mu = np.full(rho_cgs.size, 0.62)
    mu[::3] = 1.3
    rho_unit, p_unit = _code_units(MSUN, RSUN)
    e_unit = G * MSUN / RSUN
    p, u, g1, _, _, _, _ = core().sc_gas_rad(rho_cgs / rho_unit, t_k, mu)
    p_gas = rho_cgs * K_B * t_k / (mu * M_U)
    p_rad = A_RAD * t_k**4 / 3.0
    u_cgs = 1.5 * K_B * t_k / (mu * M_U) + A_RAD * t_k**4 / rho_cgs
    beta = p_gas / (p_gas + p_rad)
    g1_ref = beta + (4 - 3 * beta) ** 2 * (2.0 / 3.0) / (beta + 8.0 * (1 - beta))
    np.testing.assert_allclose(p * p_unit, p_gas + p_rad, rtol=1e-10)
    np.testing.assert_allclose(u * e_unit, u_cgs, rtol=1e-10)
    np.testing.assert_allclose(g1, g1_ref, rtol=1e-10)
    # the grid spans both limits: Gamma_1 from 5/3 (gas) down to near 4/3 (radiation)
    assert g1.max() > 1.66 and g1.min() < 1.34


# Validation V96 (README)
@pytest.mark.parametrize("munit,runit", [(MSUN, RSUN), (0.3 * MSUN, 12.0 * RSUN)])
def test_temperature_inversions_round_trip(munit: float, runit: float) -> None:
    set_input(munit=munit, runit=runit)
    rho_cgs, t_k = _grid()
    rho_unit, _ = _code_units(munit, runit)
    mu = np.full(rho_cgs.size, 0.62)
    _, _, _, _, t_u, t_p, t_s = core().sc_gas_rad(rho_cgs / rho_unit, t_k, mu)
    for name, found in (("T(rho, u)", t_u), ("T(rho, P)", t_p), ("T(rho, s)", t_s)):
        assert np.all(np.isfinite(found)), name
        worst = float(np.max(np.abs(found / t_k - 1.0)))
        assert worst < 1e-12, f"{name}: worst relative error {worst:.2e}"


def test_inversion_refuses_bad_states() -> None:
    """u <= 0 or rho <= 0 has no temperature: -1, never a NaN."""
    set_input()
    rho = np.array([1.0, -1.0, 0.0, 1.0])
    tk = np.array([1e6, 1e6, 1e6, 1e6])
    mu = np.full(4, 0.62)
    _, _, _, _, t_u, t_p, _ = core().sc_gas_rad(rho, tk, mu)
    assert t_u[0] > 0 and np.all(t_u[1:3] == -1) and np.all(t_p[1:3] == -1)


# Validation V97 (README)
@pytest.mark.parametrize("nav,neos", [(0, 0), (2, 0), (4, 0), (2, 1)])
def test_energy_equation_conserves(nav: int, neos: int) -> None:
    """d/dt (T + U) = sum m v.a_hydro + sum m du/dt = 0 to round-off (1e-12 of the power):
    m_i du_i/dt returns to particle i exactly the work its h-term forces do, and the AV heats
    by the work it takes (NEOS = 1 with per-particle mu and radiation: the same identity)."""
    p = _cloud(1000, 7)   # the clumpy cloud of test_gradh; its A values serve as u
    x, v, m, h, u = p.x, p.v, p.m, p.h, p.a
    n = len(m)
    set_input(nnopt=48, nnmax=400, gam=5.0 / 3.0, nrelax=0, ngr=0, hmax=-1.0, ngradh=1,
              nintvar=2, neos=neos, nav=nav, alpha=1.0, beta=2.0, eta2=0.01,
              munit=MSUN * 1e3, runit=RSUN)
    load_particles(*x.T, m, h.copy(), u.copy(), v=tuple(v.T))
    core().sc_nene_rhos(n)
    if nav == 4:
        core().sc_av_switch(n, 1, 0.0)
    acc = np.stack(core().sc_hydro(n), axis=1)
    dudt = core().sc_adots(n)
    power = float(np.sum(m[:, None] * v * acc))
    heating = float(np.sum(m * dudt))
    assert abs(power) > 1e-3
    assert abs(power + heating) < 1e-12 * abs(power), (power, heating)
