"""The variational (grad-h) SPH of NGRADH = 1 (fortran/gradh.f90, forces.owner_gradh_pairs)
against its own equations and the conservation laws it is derived to satisfy.

* The h-density solve: every particle's kernel-weighted neighbour number (4 pi/3)(2h)^3 n_i
  equals NNOPT to the solver's tolerance (1e-6 by default, 1e-12 here, so that the equations
  are checked to round-off), and rho_i, psi_i equal an independent numpy evaluation
  (tests/sph_numpy.GradhSums) to round-off.
* The accelerations equal the numpy form of the grad-h force to round-off (1e-12 of the term
  magnitudes, as tests/test_sph_sums.py), and conserve linear momentum to round-off.
* Energy, the point of the formulation: the rate of the thermal energy U(x) = sum m A rho^(G-1)
  /(G-1), by finite differences of the positions along v with h re-solved each time, equals
  -sum m v.a. This is what makes the equations conservative; the same force without its grad-h
  (Omega) terms fails it by orders of magnitude (checked too, so the test tells them apart).
* The AV work sum m v.a_AV and the heating sum m rho^(G-1)/(G-1) dA/dt cancel to round-off
  (NAV = 2 and the Cullen-Dehnen switch NAV = 4).
The cloud is clumpy, with unequal masses and varying h (the number-density form is what sets h).
"""

from __future__ import annotations

import numpy as np
import pytest

from corehelp import core, load_particles, set_input
from sph_numpy import GradhSums, Particles, SPHSums

GAM = 5.0 / 3.0
NNOPT = 48
ROUND_OFF = 1e-12
KERNELS = [0, 1, 2]


def _cloud(n: int = 1200, seed: int = 5) -> Particles:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3)) * 0.5
    v = x @ rng.normal(size=(3, 3)).T + 0.3 * rng.normal(size=(n, 3))
    h = 0.08 + 0.1 * rng.random(n)
    m = rng.uniform(0.5, 1.5, n) / n
    a = rng.uniform(0.5, 1.0, n)
    return Particles(x=x, v=v, m=m, h=h, a=a)


def _solve(p: Particles, x: np.ndarray | None = None, nkernel: int = 0, ngradh: int = 1,
           **inputs: float | int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Load the particles (at positions x) and run the density step; (h, rho, nn, psi)."""
    settings = dict(nnopt=NNOPT, nnmax=400, gam=GAM, nrelax=0, ngr=0, hmax=-1.0,
                    ngradh=ngradh, nkernel=nkernel)
    set_input(**(settings | inputs))
    pos = p.x if x is None else x
    load_particles(*pos.T, p.m, p.h.copy(), p.a, v=tuple(p.v.T))
    return core().sc_nene_rhos(len(p.m))


@pytest.fixture(autouse=True)
def _tight_solve():
    """The h-density solve to 1e-12 of NNOPT in these tests (default 1e-6)."""
    core().sc_gradh_tolerance(1e-12)
    yield
    core().sc_gradh_tolerance(0.0)


def _hydro(n: int) -> np.ndarray:
    return np.stack(core().sc_hydro(n), axis=1)


# Validation V75 (README)
@pytest.mark.parametrize("nkernel", KERNELS)
def test_h_density_solve(nkernel: int) -> None:
    p = _cloud()
    h, rho, nn, psi = _solve(p, nkernel=nkernel)
    ref = GradhSums(Particles(p.x, p.v, p.m, h, p.a), GAM, nkernel, NNOPT)
    # the constraint, to the solver's tolerance (1e-12 of NNOPT here)
    assert np.max(np.abs(ref.neighbour_number - NNOPT)) <= 1e-12 * NNOPT
    # the lists are cut to r < 2h: NN counts exactly the kernel's neighbours
    np.testing.assert_array_equal(nn, np.sum(ref.r2 < 4.0 * h[:, None] ** 2, axis=1))
    np.testing.assert_allclose(rho, ref.rho, rtol=ROUND_OFF)
    # psi: a difference of sums (d rho/d h), compared on the scale of m/Omega
    scale = np.sum(p.m[None, :] * np.abs(ref.d_i) * ref.r2, axis=1) * h / 3.0
    assert np.max(np.abs(psi - ref.psi) / scale) < 1e-10
    assert np.all(ref.omega > 0)
    # the default tolerance of a run: 1e-6 of NNOPT
    core().sc_gradh_tolerance(0.0)
    h, *_ = _solve(p, nkernel=nkernel)
    ref = GradhSums(Particles(p.x, p.v, p.m, h, p.a), GAM, nkernel, NNOPT)
    assert np.max(np.abs(ref.neighbour_number - NNOPT)) <= 1e-6 * NNOPT


# Validation V76 (README)
@pytest.mark.parametrize("nkernel", KERNELS)
def test_pressure_force_and_momentum(nkernel: int) -> None:
    p = _cloud()
    h, *_ = _solve(p, nkernel=nkernel, nav=0)
    acc = _hydro(len(p.m))
    ref = GradhSums(Particles(p.x, p.v, p.m, h, p.a), GAM, nkernel, NNOPT)
    want, scale = ref.pressure_accelerations()
    err = np.max(np.abs(acc - want).max(axis=1) / scale)
    assert err < ROUND_OFF, f"max error {err:.2e} of the term magnitudes"
    mom = np.sum(p.m[:, None] * acc, axis=0)
    assert np.max(np.abs(mom)) < 1e-14 * np.sum(p.m[:, None] * np.abs(acc))


def _thermal_energy_rate(p: Particles, nkernel: int, ngradh: int, eps: float) -> float:
    """d/dt of U = sum m A rho^(G-1)/(G-1) along x + t v, by a central difference of step eps
    (the densities, and for NGRADH = 1 the h, re-solved at each position)."""
    def energy(x: np.ndarray) -> float:
        _, rho, _, _ = _solve(p, x, nkernel=nkernel, ngradh=ngradh, nav=0)
        return float(np.sum(p.m * p.a * rho ** (GAM - 1.0)) / (GAM - 1.0))
    return (energy(p.x + eps * p.v) - energy(p.x - eps * p.v)) / (2.0 * eps)


# Validation V77 (README)
@pytest.mark.parametrize("nkernel", KERNELS)
def test_semi_discrete_energy_conservation(nkernel: int) -> None:
    p = _cloud()
    _solve(p, nkernel=nkernel, nav=0)
    power = float(np.sum(p.m[:, None] * p.v * _hydro(len(p.m))))
    # Richardson: the O(eps^2) error of the central differences removed (measured: 1e-6 at
    # eps = 1e-5 for C6 before, < 1e-9 after)
    d1 = _thermal_energy_rate(p, nkernel, 1, 2e-5)
    d2 = _thermal_energy_rate(p, nkernel, 1, 1e-5)
    rate = (4.0 * d2 - d1) / 3.0
    assert abs(rate + power) < 1e-7 * abs(power), f"dU/dt {rate:.10e}, -m v.a {-power:.10e}"
    # without the grad-h terms (psi = 0: the same gather densities and h, the force of fixed
    # h) the same check fails by orders of magnitude: the Omega terms are what conserves
    h, *_ = _solve(p, nkernel=nkernel, nav=0)
    ref = GradhSums(Particles(p.x, p.v, p.m, h, p.a), GAM, nkernel, NNOPT)
    ref.psi = np.zeros_like(ref.psi)
    power0 = float(np.sum(p.m[:, None] * p.v * ref.pressure_accelerations()[0]))
    assert abs(rate + power0) > 1e-3 * abs(power)


# Validation V78 (README)
@pytest.mark.parametrize("nav", [1, 2, 3, 4])
def test_av_work_equals_heating(nav: int) -> None:
    """sum m v.a_AV = -sum m rho^(G-1)/(G-1) dA/dt: the AV only moves energy from kinetic to
    thermal. With NGRADH = 1 dA/dt comes from the force pass (VDOTS; ADOTS adds nothing)."""
    p = _cloud()
    n = len(p.m)
    _solve(p, nav=nav, alpha=1.0, beta=2.0, eta2=0.01)
    if nav == 4:
        core().sc_av_switch(n, 1, 0.0)   # alpha_i = ALPHA
    acc = _hydro(n)
    adot = core().sc_adots(n)   # NGRADH = 1: the rates of the force pass, unchanged
    h, rho, _, _ = core().sc_nene_rhos(n)
    heating = float(np.sum(p.m * rho ** (GAM - 1.0) * adot) / (GAM - 1.0))
    # the pressure part alone (NAV = 0) on the same particles
    _solve(p, nav=0)
    work = float(np.sum(p.m[:, None] * p.v * (acc - _hydro(n))))
    assert heating > 0 and work < 0
    assert abs(work + heating) < 1e-13 * abs(work)


# Validation V79 (README)
def test_cullen_dehnen_accelerations() -> None:
    """NAV = 4 with every alpha_i = ALPHA: the Monaghan viscosity of NAV = 2 (same ALPHA, BETA),
    term by term; with alpha_i of the numpy form, the numpy accelerations."""
    p = _cloud()
    n = len(p.m)
    h, *_ = _solve(p, nav=2, alpha=1.0, beta=2.0, eta2=0.01)
    acc2 = _hydro(n)
    _solve(p, nav=4, alpha=1.0, beta=2.0, eta2=0.01)
    alpha_i, *_ = core().sc_av_switch(n, 1, 0.0)
    np.testing.assert_array_equal(alpha_i, 1.0)
    acc4 = _hydro(n)
    ref = GradhSums(Particles(p.x, p.v, p.m, h, p.a), GAM, 0, NNOPT)
    press, scale = ref.pressure_accelerations()
    pi = ref.pi_ij(4, 1.0, 2.0, 0.01, alpha_i=np.full(n, 1.0))
    av = -np.sum((p.m[None, :] * pi * ref.dbar)[:, :, None] * ref.rij, axis=1)
    av_scale = np.sum(np.abs((p.m[None, :] * pi * ref.dbar)[:, :, None] * ref.rij), axis=(1, 2))
    err = np.max(np.abs(acc4 - press - av).max(axis=1) / (scale + av_scale))
    assert err < ROUND_OFF
    np.testing.assert_allclose(acc4, acc2, rtol=0, atol=1e-12 * np.max(np.abs(acc2)))
    assert isinstance(ref, SPHSums)


# Validation V85 (README)
def test_cullen_dehnen_switch() -> None:
    """The switch's ingredients against numpy (the cloud; accelerations a = K x + noise): G_ab =
    d v_b/d x_a and grad a linearly exact, M^-1 T with T and M the sums on the symmetrised
    kernel gradient; div v = tr G, |curl v| and d(div v)/dt = div a - G_ab G_ba from them, to
    round-off; then one step of dt: alpha_i rises to alpha_loc = ALPHA h^2 A/(vsig^2 + h^2 A)
    where compression grows, and decays as exp(-0.1 vsig dt/h) elsewhere (vsig the largest
    sound speed among i and its neighbours)."""
    p = _cloud()
    n = len(p.m)
    rng = np.random.default_rng(11)
    acc = p.x @ rng.normal(size=(3, 3)).T + 0.3 * rng.normal(size=(n, 3))
    h, rho, _, _ = _solve(p, nav=4, alpha=1.0, beta=2.0, eta2=0.01)
    core().sc_set_accelerations(*acc.T)
    dt = 1e-3
    alpha0 = np.full(n, 1.0)
    alpha_i, dv, cv, ddv = core().sc_av_switch(n, 1, dt)
    ref = GradhSums(Particles(p.x, p.v, p.m, h, p.a), GAM, 0, NNOPT)
    w = p.m[None, :] * ref.dbar
    # T_ab(i) = -sum_j m_j Dbar_ij (r_ij)_a (v_ij)_b, M_ab(i) = -sum_j m_j Dbar_ij (r_ij)_a (r_ij)_b
    moment = -np.einsum("ij,ija,ijb->iab", w, ref.rij, ref.rij)
    assert np.all(np.linalg.det(moment) > 1e-3 * (np.trace(moment, axis1=1, axis2=2) / 3) ** 3)
    g = np.linalg.solve(moment, -np.einsum("ij,ija,ijb->iab", w, ref.rij, ref.vij))
    aij = acc[:, None, :] - acc[None, :, :]
    diva = np.trace(np.linalg.solve(moment, -np.einsum("ij,ija,ijb->iab", w, ref.rij, aij)),
                    axis1=1, axis2=2)
    mag = np.einsum("ij,ij->i", np.abs(w), np.sqrt(ref.r2)) / rho
    vmag, amag = np.max(np.abs(p.v)) * 2, np.max(np.abs(acc)) * 2
    np.testing.assert_allclose(dv, np.trace(g, axis1=1, axis2=2), rtol=0,
                               atol=1e-12 * vmag * mag.max())
    want = diva - np.einsum("iab,iba->i", g, g)
    scale = amag * mag + (vmag * mag) ** 2
    assert np.max(np.abs(ddv - want) / scale) < 1e-12
    # the update of one step, from alpha_i = ALPHA
    cs = np.sqrt(GAM * p.a * rho ** (GAM - 1.0))
    vsig = cs.copy()
    inside = ref.r2 < 4.0 * h[:, None] ** 2
    for i in range(n):
        vsig[i] = max(vsig[i], cs[inside[i]].max(), cs[inside[:, i]].max())
    xi = dv**2 / (dv**2 + cv**2 + (1e-5 * vsig / h) ** 2)
    growth = h**2 * xi * np.maximum(0.0, -ddv)
    aloc = np.where(growth > 0, growth / (vsig**2 + growth), 0.0)
    expect = np.where(aloc >= alpha0, aloc,
                      aloc + (alpha0 - aloc) * np.exp(-0.1 * vsig * dt / h))
    np.testing.assert_allclose(alpha_i, expect, rtol=1e-12, atol=1e-15)
    assert np.all(alpha_i <= 1.0) and np.any(alpha_i < 1.0)


# Validation V112 (README)
def test_switch_gradients_are_linearly_exact() -> None:
    """NAV = 4's velocity and acceleration gradients on the cloud (1200 particles, half of them
    in its thin outskirts) for linear fields v = x K^T + v0, a = x L^T + a0: G = K^T and div a =
    tr L for every particle to 1e-10 relative; rigid rotation with its centripetal acceleration
    (v = Omega x r, a = Omega x v) gives d(div v)/dt = 0 to the same accuracy, so the switch stays
    off in it. The standard SPH estimate (M = rho I) misses G by up to O(1) at the surface: the
    check fails there by more than 10%."""
    p = _cloud()
    n = len(p.m)
    rng = np.random.default_rng(7)
    k, l_mat = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    for v, acc, want_div, want_ddiv in (
        (p.x @ k.T + 0.2, p.x @ l_mat.T - 0.4, np.trace(k), np.trace(l_mat) - np.trace(k @ k)),
        (np.cross([0.0, 0.0, 0.7], p.x), np.cross([0.0, 0.0, 0.7], np.cross([0.0, 0.0, 0.7], p.x)),
         0.0, 0.0)):
        q = Particles(p.x, v, p.m, p.h, p.a)
        _solve(q, nav=4, alpha=1.0, beta=2.0, eta2=0.01)
        core().sc_set_accelerations(*acc.T)
        _, dv, cv, ddv = core().sc_av_switch(n, 1, 0.0)
        vscale = np.max(np.abs(np.linalg.eigvals(k)))
        np.testing.assert_allclose(dv, want_div, rtol=0, atol=1e-10 * vscale)
        np.testing.assert_allclose(ddv, want_ddiv, rtol=0, atol=1e-10 * vscale**2 * 10)
    # curl of the rotation: 2 Omega everywhere
    np.testing.assert_allclose(cv, 1.4, rtol=1e-10)
    # the uncorrected estimate on the same particles, for contrast
    h, rho, *_ = _solve(Particles(p.x, p.x @ k.T, p.m, p.h, p.a), nav=4)
    ref = GradhSums(Particles(p.x, p.x @ k.T, p.m, h, p.a), GAM, 0, NNOPT)
    w = p.m[None, :] * ref.dbar
    plain = -np.einsum("ij,ija,ija->i", w, ref.rij, ref.vij) / rho
    assert np.max(np.abs(plain - np.trace(k))) > 0.1 * abs(np.trace(k))
