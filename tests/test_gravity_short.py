"""The self-gravity of NGRADH = 1 (fortran/gravity_short.f90, gravity_fft.qgrav_long) against
direct summation with the same kernel softening and against its own energy.

* The softened pair potential of each kernel (the code's Hermite tables) equals an independent
  adaptive quadrature of the kernel's mass distribution to 1e-9 (the tables' interpolation
  error is ~1e-12; quadrature and the numpy interpolation of the reference leave ~1e-10), and
  is -1/r beyond 2h.
* Forces and potentials against direct O(N^2) summation (tests/sph_numpy.kernel_softened_gravity:
  the pair force of the symmetrised kernel potential plus the grad-h term of Price & Monaghan
  2007): the issue's target is an rms relative force error <= 1% for the relaxed 1es star and
  the potential energy within 1e-3. Measured: 0.93e-3 rms and 2.6e-6 for the star (the CIC mesh
  of NGRADH = 0: 3.1e-2 and 1.3e-3). The bounds here are 5e-3 and 1e-4: losing the grad-h term
  (2% at the star's surface), the short-range pairs or the exact split (a truncation bias of
  3e-4 in W) fails them.
* Energy consistency, the point of the method: in a fixed box the force is minus the gradient
  of the reported W = (1/2) sum m Phi. dW/de along a random displacement, with h re-solved at
  every position (central differences), equals -sum m g . delta to 1e-6 (measured 2e-10 at
  e = 1e-6; without the grad-h term the two differ by 7%), also with particles off the mesh
  (monopole).
* Momentum: the pair parts are antisymmetric, so sum m g comes from the mesh's self force only:
  below 1e-4 of sum m |g|.
* The two-level mesh (a few particles far out stretch the NGR = 2 box, so a fine mesh covers the
  bulk): forces against direct summation (measured 6.2e-3 rms, W 7.5e-6; bound 1.5e-2, the
  issue's 2% for a collision with ejecta) and the energy gradient (6e-8; the interior particles
  move, so that the fine box stays where it is).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from corehelp import comm_handle, core, load_particles, set_input
from sph_numpy import kernel_softened_gravity, softened_potential_table

REF = Path(__file__).resolve().parents[2] / "shared" / "reference"
KERNELS = [0, 1, 2]
BOX = dict(xgrmin=-1.6, xgrmax=1.6, ygrmin=-1.6, ygrmax=1.6, zgrmin=-1.6, zgrmax=1.6)


@pytest.fixture(autouse=True)
def _tight_solve():
    """The h-density solve to 1e-13 of NNOPT (so that finite differences see a smooth h)."""
    core().sc_gradh_tolerance(1e-13)
    yield
    core().sc_gradh_tolerance(0.0)


def _cloud(n: int = 1500, seed: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3)) * 0.3
    h = 0.08 + 0.1 * rng.random(n)
    m = rng.uniform(0.5, 1.5, n) / n
    return x, m, h


def _gravity(x: np.ndarray, m: np.ndarray, h: np.ndarray, nkernel: int = 0, ngr: int = 1,
             ngrav: int = 64, **box: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Load, solve h (NGRADH = 1) and compute the gravity: (g (n, 3), Phi, solved h, npout)."""
    n = len(m)
    set_input(n=n, nnopt=48, nnmax=600, gam=5.0 / 3.0, nrelax=0, ngr=ngr, hmax=-1.0,
              ngradh=1, nkernel=nkernel, ngrav=ngrav, **(BOX | box))
    load_particles(*x.T, m, h.copy(), np.ones(n))
    hs, _rho, _nn, _psi = core().sc_nene_rhos(n)
    gx, gy, gz, pot, npout, _rs = core().sc_self_gravity(comm_handle(), n)
    return np.stack([gx, gy, gz], axis=1), pot, hs, npout


# Validation V86 (README)
@pytest.mark.parametrize("nkernel", KERNELS)
def test_softened_pair_potential(nkernel: int) -> None:
    qs, phi, dphi = softened_potential_table(nkernel)
    h = 0.7
    r = qs[1:-1] * h
    code_phi, code_dphi = core().sc_softened_pair(nkernel, r, h)
    assert np.max(np.abs(code_phi - phi[1:-1] / h)) < 1e-9
    assert np.max(np.abs(code_dphi - dphi[1:-1] / h**2)) < 1e-9
    far = np.array([2.0 * h, 2.5 * h, 10.0])
    far_phi, far_dphi = core().sc_softened_pair(nkernel, far, h)
    assert np.allclose(far_phi, -1.0 / far, rtol=1e-14)
    assert np.allclose(far_dphi, 1.0 / far**2, rtol=1e-14)
    # continuity at the edge of the kernel
    edge_phi, edge_dphi = core().sc_softened_pair(nkernel, np.array([2.0 * h * (1 - 1e-9)]), h)
    assert abs(edge_phi[0] + 1.0 / (2.0 * h)) < 1e-8
    assert abs(edge_dphi[0] - 1.0 / (2.0 * h) ** 2) < 1e-8


# Validation V86 (README)
@pytest.mark.parametrize("nkernel", [0, 2])
def test_forces_against_direct_summation_cloud(nkernel: int) -> None:
    x, m, h = _cloud()
    g, pot, hs, npout = _gravity(x, m, h, nkernel)
    assert npout == 0
    pot_d, g_d = kernel_softened_gravity(x, m, hs, nkernel, softened_potential_table(nkernel))
    err = np.linalg.norm(g - g_d, axis=1) / np.linalg.norm(g_d, axis=1)
    assert np.sqrt(np.mean(err**2)) < 5e-3
    w, w_d = 0.5 * np.sum(m * pot), 0.5 * np.sum(m * pot_d)
    assert abs(w / w_d - 1.0) < 1e-4
    momentum = np.linalg.norm(np.sum(m[:, None] * g, axis=0))
    assert momentum < 1e-4 * np.sum(m * np.linalg.norm(g, axis=1))


# Validation V86 (README)
def test_forces_against_direct_summation_relaxed_star() -> None:
    from starcrash import io

    d = io.read_dump(REF / "1es" / "out010.sph")
    x = np.stack([d.x, d.y, d.z], axis=1).astype(float)
    m = d.am.astype(float)
    box = dict(xgrmin=-1.5, xgrmax=1.5, ygrmin=-1.5, ygrmax=1.5, zgrmin=-1.5, zgrmax=1.5)
    g, pot, hs, npout = _gravity(x, m, d.hp.astype(float), 0, ngr=1, **box)
    assert npout == 0
    pot_d, g_d = kernel_softened_gravity(x, m, hs, 0, softened_potential_table(0))
    err = np.linalg.norm(g - g_d, axis=1) / np.linalg.norm(g_d, axis=1)
    assert np.sqrt(np.mean(err**2)) < 5e-3
    assert abs(np.sum(m * pot) / np.sum(m * pot_d) - 1.0) < 1e-4


def _energy_gradient_mismatch(x: np.ndarray, m: np.ndarray, h: np.ndarray, eps: float,
                              **box: float) -> tuple[float, int]:
    rng = np.random.default_rng(11)
    delta = rng.normal(size=x.shape)
    g, _pot, _hs, npout = _gravity(x, m, h, **box)
    analytic = -np.sum(m[:, None] * g * delta)
    wp = 0.5 * np.sum(m * _gravity(x + eps * delta, m, h, **box)[1])
    wm = 0.5 * np.sum(m * _gravity(x - eps * delta, m, h, **box)[1])
    return abs((wp - wm) / (2 * eps) - analytic) / abs(analytic), npout


# Validation V87 (README)
def test_force_is_the_gradient_of_the_potential_energy() -> None:
    x, m, h = _cloud()
    mismatch, npout = _energy_gradient_mismatch(x, m, h, 1e-5)
    assert npout == 0
    assert mismatch < 1e-6


# Validation V87 (README)
def test_force_is_the_gradient_off_the_mesh() -> None:
    """A box that leaves the cloud's outskirts off the mesh: the monopole and the outside pairs
    (gravity_fft.off_grid_long) are part of the same energy."""
    x, m, h = _cloud()
    box = dict(xgrmin=-0.5, xgrmax=0.5, ygrmin=-0.5, ygrmax=0.5, zgrmin=-0.5, zgrmax=0.5)
    mismatch, npout = _energy_gradient_mismatch(x, m, h, 1e-6, **box)
    assert npout > 50
    assert mismatch < 1e-6


def _cloud_with_far_group() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cloud and five particles (0.3% of the mass) at x ~ 4: the NGR = 2 box is five times
    wider than the bulk that the fine mesh covers."""
    rng = np.random.default_rng(5)
    x = np.vstack([rng.normal(size=(1500, 3)) * 0.3,
                   rng.normal(size=(5, 3)) * 0.2 + [4.0, 0.0, 0.0]])
    h = 0.08 + 0.1 * rng.random(len(x))
    m = rng.uniform(0.5, 1.5, len(x)) / len(x)
    return x, m, h


def _two_level_gravity(x: np.ndarray, m: np.ndarray, h: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    n = len(m)
    set_input(n=n, nnopt=48, nnmax=2000, gam=5.0 / 3.0, nrelax=0, ngr=2, hmax=-1.0, ngradh=1,
              nkernel=0, ngrav=64)
    load_particles(*x.T, m, h.copy(), np.ones(n))
    hs, _rho, _nn, _psi = core().sc_nene_rhos(n)
    gx, gy, gz, pot, _npout, rs = core().sc_self_gravity(comm_handle(), n)
    return np.stack([gx, gy, gz], axis=1), pot, hs, rs


# Validation V86 (README)
def test_two_level_mesh_against_direct_summation() -> None:
    x, m, h = _cloud_with_far_group()
    g, pot, hs, rs = _two_level_gravity(x, m, h)
    coarse_rs = 0.8 * np.max(np.ptp(x, axis=0)) / (64 - 2.2)
    assert rs < 0.5 * coarse_rs   # the fine level is in use
    pot_d, g_d = kernel_softened_gravity(x, m, hs, 0, softened_potential_table(0))
    err = np.linalg.norm(g - g_d, axis=1) / np.linalg.norm(g_d, axis=1)
    assert np.sqrt(np.mean(err**2)) < 1.5e-2
    assert abs(np.sum(m * pot) / np.sum(m * pot_d) - 1.0) < 1e-4


# Validation V87 (README)
def test_two_level_force_is_the_gradient() -> None:
    x, m, h = _cloud_with_far_group()
    rng = np.random.default_rng(11)
    delta = rng.normal(size=x.shape)
    delta[np.linalg.norm(x, axis=1) > 0.5] = 0
    eps = 1e-6
    g, _pot, _hs, _rs = _two_level_gravity(x, m, h)
    analytic = -np.sum(m[:, None] * g * delta)
    wp = 0.5 * np.sum(m * _two_level_gravity(x + eps * delta, m, h)[1])
    wm = 0.5 * np.sum(m * _two_level_gravity(x - eps * delta, m, h)[1])
    assert abs((wp - wm) / (2 * eps) - analytic) / abs(analytic) < 1e-6
