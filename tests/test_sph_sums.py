"""Direct value checks of the SPH sums (spec §2, §4, §5) against an independent numpy evaluation.

tests/sph_numpy.py evaluates the spec's closed forms with dense pair matrices; the core sums
the same terms over its neighbour lists in another order. Agreement is therefore required at
round-off level: an error per particle below 1e-12 of the sum of the magnitudes of its terms
(double precision gives ~1e-16 per term; the lists hold <= 150 terms, so 1e-12 leaves three
orders of margin and still catches any factor wrong by more than 1e-10). The analytic
velocity fields check what the estimates mean, not only that two codes agree: a rigid rotation
has exactly zero SPH divergence and a uniform expansion exactly zero SPH curl (pairwise
identities), and on a cubic lattice the estimates of a linear field approach their continuum
values. Each check runs in well under a second (tests/PLANTED_BUGS.md: which test catches what).
"""

from __future__ import annotations

import numpy as np
import pytest

from corehelp import core, load_particles, set_input
from sph_numpy import Particles, SPHSums, kernel_dw, kernel_w

GAM = 5.0 / 3.0
ALPHA, BETA, ETA2 = 1.0, 2.0, 0.01
ROUND_OFF = 1e-12
KERNELS = [0, 1, 2]   # NKERNEL: cubic spline, Wendland C6, Wendland C4


def _cloud(n: int = 2000, seed: int = 3) -> Particles:
    """A clumpy random cloud with varying h, m and A, and a velocity field with divergence,
    curl and noise (so that every AV branch and both pair signs occur)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3)) * 0.5
    grad = rng.normal(size=(3, 3))
    v = x @ grad.T + 0.3 * rng.normal(size=(n, 3))
    h = 0.08 + 0.1 * rng.random(n)
    m = rng.uniform(0.5, 1.5, n) / n
    a = rng.uniform(0.5, 1.0, n)
    return Particles(x=x, v=v, m=m, h=h, a=a)


def _load(p: Particles, **inputs: float | int) -> None:
    """Hand the particles to the core and build its lists and densities (NENE, RHOS)."""
    settings = dict(nnopt=48, nnmax=400, gam=GAM, nrelax=0, alpha=ALPHA, beta=BETA, eta2=ETA2)
    set_input(**(settings | inputs))
    load_particles(*p.x.T, p.m, p.h, p.a, v=tuple(p.v.T))
    nn, _ = core().sc_nene(len(p.m), 400)
    assert nn.max() < 400
    core().sc_rhos(len(p.m))


def _assert_round_off(got: np.ndarray, want: np.ndarray, scale: np.ndarray, what: str) -> None:
    # a particle without neighbours has no terms (scale 0): its value must be exactly 0
    err = np.max(np.abs(got - want) / np.where(scale > 0, scale, 1.0))
    assert err < ROUND_OFF, f"{what}: max error {err:.2e} of the term magnitudes"


def _velocity_gradient_magnitude(p: Particles, ref: SPHSums) -> np.ndarray:
    """The scale of the round-off of div v and curl v: sum_j m_j |Dbar_ij| r_ij |v_ij| / rho_i."""
    return np.sum(p.m[None, :] * np.abs(ref.dbar) * np.sqrt(ref.r2)
                  * np.linalg.norm(ref.vij, axis=2), axis=1) / ref.rho


def _hk_q_magnitude(p: Particles, ref: SPHSums, mag: np.ndarray) -> np.ndarray:
    """q_i with div v replaced by ``mag``, the magnitude of its terms (the scale of q's
    round-off, :func:`_velocity_gradient_magnitude`)."""
    return ALPHA * p.h * ref.rho * ref.cs * mag + BETA * p.h**2 * ref.rho * mag**2


# Validation V57 (README)
@pytest.mark.parametrize("nkernel", KERNELS)
def test_kernel_is_the_cubic_spline_polynomial(nkernel: int):
    """W and W'/u of the core against the spec §2 polynomials, and the Wendland kernels
    against Dehnen & Aly's form (a normalisation off by 1e-3, or any changed coefficient,
    fails)."""
    u = np.linspace(0.0, 2.2, 2201)
    w, dw = core().sc_kernel(u, nk=nkernel)
    np.testing.assert_allclose(w, kernel_w(u, nkernel), rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(dw, kernel_dw(u, nkernel), rtol=1e-13, atol=1e-16)


# Validation V58 (README)
@pytest.mark.parametrize("nkernel", KERNELS)
def test_density_and_pressure_term_against_numpy(nkernel: int):
    p = _cloud()
    _load(p, nkernel=nkernel)
    rho, por2 = core().sc_rhos(len(p.m))
    ref = SPHSums(p, GAM, nkernel)
    np.testing.assert_allclose(rho, ref.rho, rtol=ROUND_OFF)
    np.testing.assert_allclose(por2, ref.por2, rtol=ROUND_OFF)


# Validation V58 (README)
@pytest.mark.parametrize("nkernel", KERNELS)
@pytest.mark.parametrize("nav", [0, 1, 2, 3])
def test_hydro_accelerations_against_numpy(nav: int, nkernel: int):
    """VDOTS without gravity (BALVDOTS, CLAVDOTS, NEWVDOTS): pressure + AV accelerations of
    every particle, against a_i = -sum_j m_j (P_i/rho_i^2 + P_j/rho_j^2 + Pi_ij) grad Wbar."""
    p = _cloud()
    _load(p, nav=nav, nkernel=nkernel)
    acc = np.stack(core().sc_hydro(len(p.m)), axis=1)
    ref = SPHSums(p, GAM, nkernel)
    pi = ref.pi_ij(nav, ALPHA, BETA, ETA2)
    if nav:
        assert np.count_nonzero(pi) > 10_000, "too few approaching pairs to test the AV"
    want, scale = ref.accelerations(pi)
    _assert_round_off(acc, want, scale[:, None], f"NAV = {nav} accelerations")


# Validation V59 (README)
@pytest.mark.parametrize("nkernel", KERNELS)
@pytest.mark.parametrize("nav", [1, 2, 3])
def test_entropy_rates_against_numpy(nav: int, nkernel: int):
    """ADOTS (BALADOTS, CLAADOTS, NEWADOTS): dA/dt of every particle."""
    p = _cloud()
    _load(p, nav=nav, nkernel=nkernel)
    da = core().sc_adots(len(p.m))
    ref = SPHSums(p, GAM, nkernel)
    pi = ref.pi_ij(nav, ALPHA, BETA, ETA2)
    want = ref.entropy_rates(pi)
    if nav == 3:
        # Pi_ij = q_i/rho_i^2 + q_j/rho_j^2 carries the round-off of div v, which is relative
        # to the magnitude of its terms, not to div v itself: bound Pi by those magnitudes
        qmag = _hk_q_magnitude(p, ref, _velocity_gradient_magnitude(p, ref)) / ref.rho**2
        pi = np.where(pi != 0, qmag[:, None] + qmag[None, :], 0.0)
    terms = np.abs(p.m[None, :] * pi * ref.w * ref.dbar)
    scale = 0.5 * (GAM - 1.0) * np.sum(terms, axis=1) / ref.rho ** (GAM - 1.0)
    _assert_round_off(da, want, scale, f"NAV = {nav} dA/dt")
    assert np.all(da >= -ROUND_OFF * scale), "AV must not lower the entropy"


# Validation V60 (README)
@pytest.mark.parametrize("nkernel", KERNELS)
def test_viscosity_ingredients_against_numpy(nkernel: int):
    """CALCDIVV/GETCURLV, the Balsara switch and the Hernquist-Katz q of every particle."""
    p = _cloud()
    _load(p, nav=1, nkernel=nkernel)
    dv, cv, cs, fbal, qhk = core().sc_viscosity_fields(len(p.m))
    ref = SPHSums(p, GAM, nkernel)
    mag = _velocity_gradient_magnitude(p, ref)
    _assert_round_off(dv, ref.divv(), mag, "div v")
    _assert_round_off(cv, ref.curlv(), mag, "abs(curl v)")
    np.testing.assert_allclose(cs, ref.cs, rtol=ROUND_OFF)
    # f = |d| / (|d| + |c| + e): its error is at most 2 (|err d| + |err c|) / denominator
    den = np.abs(ref.divv()) + ref.curlv() + 1e-5 * ref.cs / p.h
    _assert_round_off(fbal, ref.balsara(), mag / den, "Balsara factor")
    q = ref.hk_q(ALPHA, BETA)
    assert 0.2 < np.mean(q > 0) < 0.8, "both signs of div v must occur"
    _assert_round_off(qhk, q, _hk_q_magnitude(p, ref, mag), "Hernquist-Katz q")


def _lattice(velocity) -> tuple[Particles, np.ndarray]:
    """A 14^3 cubic lattice (spacing 1, h = 1.3, about 80 neighbours), equal masses and A,
    with v = velocity(x); returns the particles and a mask of those further than 2h + 1 from
    the surface (their neighbourhoods are complete and symmetric)."""
    g = np.arange(14, dtype=float) - 6.5
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    n = len(x)
    p = Particles(x=x, v=velocity(x), m=np.full(n, 1.0), h=np.full(n, 1.3), a=np.full(n, 1.0))
    inner = np.all(np.abs(x) < 6.5 - 2 * 1.3 - 1, axis=1)
    return p, inner


# the discrete normalisation sum_j (m_j/rho_i) x_ij dW/dx of a complete lattice neighbourhood
# differs from 1 by 3.8e-3 (cubic spline, h = 1.3 spacings: measured div v = 2.98863 H and
# abs(curl v) = 1.99242 Omega, 0.99621 S): the analytic values hold to that, tested at 5e-3
LATTICE = 5e-3


# Validation V61 (README)
@pytest.mark.parametrize(
    "field, div, curl, balsara",
    [
        ("expansion", 3.0, 0.0, 1.0),   # v = H r, H = 0.1: div = 3H, curl = 0, f -> 1
        ("rotation", 0.0, 2.0, 0.0),    # v = Omega z x r, Omega = 0.1: div = 0, |curl| = 2 Omega
        ("shear", 0.0, 1.0, 0.0),       # v = (S y, 0, 0), S = 0.1: div = 0, |curl| = S
    ],
)
def test_viscosity_ingredients_of_analytic_flows(field: str, div: float, curl: float,
                                                 balsara: float):
    """div v, abs(curl v) and the Balsara switch of three linear flows, in units of the rate 0.1."""
    rate = 0.1
    fields = {
        "expansion": lambda x: rate * x,
        "rotation": lambda x: rate * np.stack([-x[:, 1], x[:, 0], 0 * x[:, 2]], axis=1),
        "shear": lambda x: rate * np.stack([x[:, 1], 0 * x[:, 0], 0 * x[:, 2]], axis=1),
    }
    p, inner = _lattice(fields[field])
    _load(p, nav=1, nnopt=80)
    dv, cv, cs, fbal, _ = core().sc_viscosity_fields(len(p.m))
    assert inner.sum() > 100
    np.testing.assert_allclose(dv[inner] / rate, div, atol=LATTICE * 3, rtol=LATTICE)
    np.testing.assert_allclose(cv[inner] / rate, curl, atol=LATTICE * 3, rtol=LATTICE)
    # the Balsara switch of each flow: 1 - 1e-5 c/h / |div v| for the expansion, 0 for the rest
    tol = 1e-5 * cs[inner].max() / p.h[0] / (3 * rate) + LATTICE
    np.testing.assert_allclose(fbal[inner], balsara, atol=tol)
    if field == "rotation":
        # sum_j m_j (Omega x r_ji) . r_ij Dbar = 0 pair by pair: zero everywhere, surface too
        assert np.max(np.abs(dv)) < 1e-14 * rate
        assert np.max(fbal) < 1e-10
    if field == "expansion":
        # v_ij x r_ij = H r_ij x r_ij = 0 pair by pair (to the round-off of H x_i - H x_j)
        assert np.max(cv) < 1e-14 * rate
