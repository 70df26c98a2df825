"""Whole runs of the single-star core through starcrash.x (spec §8, §9.5, §9.6, §10).

Relaxed 1es star against the Lane-Emden n = 1 polytrope and the original's
out010.sph; the dynamical run from the original's relaxed star; MPI rank
independence; bit-exact restarts with 8-byte dumps.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import reference_file
from corehelp import run_exe, write_init, write_input
from starcrash import io as scio


def _check(proc) -> None:
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


@pytest.fixture(scope="module")
def relaxed_1es(tmp_path_factory) -> Path:
    """The reference 1es inputs (N=16000 requested, relaxation to t=10), run on 2 ranks."""
    d = tmp_path_factory.mktemp("relax1es")
    shutil.copy(reference_file("1es", "sph.input"), d / "sph.input")
    shutil.copy(reference_file("1es", "sph.init"), d / "sph.init")
    _check(run_exe(d, nranks=2))
    return d


def _profile(dump: scio.Dump, edges: np.ndarray) -> np.ndarray:
    """Mass-weighted mean SPH density in radial shells."""
    r = np.sqrt(np.asarray(dump.x) ** 2 + np.asarray(dump.y) ** 2 + np.asarray(dump.z) ** 2)
    m = np.asarray(dump.am)
    idx = np.digitize(r, edges) - 1
    out = np.empty(len(edges) - 1)
    for k in range(len(edges) - 1):
        sel = idx == k
        out[k] = np.sum(m[sel] * np.asarray(dump.rho)[sel]) / np.sum(m[sel])
    return out


# Validation V11, V12, V13 (README)
def test_relaxed_1es_energies(relaxed_1es: Path) -> None:
    e = scio.read_energy(relaxed_1es / "energy.sph")
    w, u, t = e["epot"][-1], e["eint"][-1], e["ekin"][-1]
    assert e["t"][-1] == pytest.approx(10.0)
    # analytic n=1 polytrope: W = -3/4, U = 1/4 (M = R = G = 1); target 0.3% (the original: 0.64%)
    assert abs(w + 0.75) / 0.75 < 3e-3
    assert abs(u - 0.25) / 0.25 < 3e-3
    virial = (3 * (2.0 - 1) * u + w + 2 * t) / abs(w)
    assert abs(virial) < 2e-3
    # the star is at rest after relaxation with drag
    assert t < 1e-4


# Validation V14, V15 (README)
def test_relaxed_1es_profile(relaxed_1es: Path) -> None:
    ours = scio.read_dump(relaxed_1es / "out010.sph")
    ref = scio.read_dump(reference_file("1es", "out010.sph"))
    assert ours.n == ref.n == 7803
    edges = np.linspace(0.0, 0.9, 10)
    p_ours, p_ref = _profile(ours, edges), _profile(ref, edges)
    # against the original's relaxed star (same particles and physics; we reach 0.1%): 0.5%/shell
    np.testing.assert_allclose(p_ours, p_ref, rtol=0.005)
    # against Lane-Emden rho_c sin(pi r)/(pi r), rho_c = pi/4: SPH smoothing over h ~ 0.1 lowers the
    # central peak (we reach 1.5% in the central shell, 0.6% elsewhere inside r < 0.8) and the
    # outer shells, where h is comparable to the distance to the surface, deviate most
    # (4.9% at r = 0.85)
    inner = edges[:9]
    rc = 0.5 * (inner[1:] + inner[:-1])
    np.testing.assert_allclose(_profile(ours, inner), (np.pi / 4) * np.sinc(rc), rtol=0.025)


# Validation V49 (README)
def test_relaxed_1es_column_map_is_circularly_symmetric(relaxed_1es: Path) -> None:
    """Our relaxed star's column-density map (as test_plot checks the original's): the means of
    12 sectors of every ring out to 0.9 R agree to test_plot.SYMMETRY_TOL."""
    from starcrash import analysis
    from test_plot import SYMMETRY_TOL

    d = scio.read_dump(relaxed_1es / "out010.sph")
    m = analysis.sph_map(d.pos, d.am, d.hp, kind="column", npix=128, half_width=1.2)
    _, scatter = analysis.ring_asymmetry(m, rmax=0.9, nrings=9, nsectors=12)
    assert np.all(np.isfinite(scatter))
    assert scatter.max() < SYMMETRY_TOL, scatter


# Validation V16 (README)
def test_dynamical_run_conserves_energy(tmp_path: Path) -> None:
    """Restart from the original's relaxed star (dyn1es): energy drift over 5 time units."""
    shutil.copy(reference_file("dyn1es", "sph.input"), tmp_path / "sph.input")
    shutil.copy(reference_file("dyn1es", "restart_input_from_1es_out010.sph"),
                tmp_path / "restart.sph")
    _check(run_exe(tmp_path, nranks=2))
    e = scio.read_energy(tmp_path / "energy.sph")
    assert e["t"][-1] == pytest.approx(15.0)
    assert e["t"][0] < 10.1
    drift = abs(e["etot"][-1] - e["etot"][0]) / abs(e["etot"][0])
    # the original reached 9.7e-5 over the same 5 time units
    assert drift < 1e-4
    assert (tmp_path / "out015.sph").exists()


def _small_run(d: Path, nranks: int, **overrides) -> None:
    d.mkdir(parents=True, exist_ok=True)
    vals = dict(n=4000, tf=2.0, dtout=-10, nitch=10, dumpbytes=8)
    vals.update(overrides)
    write_input(d / "sph.input", **vals)
    write_init(d / "sph.init", "1es")
    _check(run_exe(d, nranks=nranks))


def _arrays(dump: scio.Dump) -> np.ndarray:
    names = ("x", "y", "z", "vx", "vy", "vz", "hp", "rho", "vxdot", "vydot", "vzdot", "grpot")
    return np.stack([np.asarray(getattr(dump, k)) for k in names])


# Validation V17 (README)
def test_one_and_two_ranks_agree(tmp_path: Path) -> None:
    _small_run(tmp_path / "r1", 1)
    _small_run(tmp_path / "r2", 2)
    d1 = scio.read_dump(tmp_path / "r1" / "out002.sph")
    d2 = scio.read_dump(tmp_path / "r2" / "out002.sph")
    assert d1.nit == d2.nit == 20
    a1, a2 = _arrays(d1), _arrays(d2)
    scale = np.max(np.abs(a1), axis=1, keepdims=True)
    # round-off only: the sums are the same terms in another order
    assert np.max(np.abs(a1 - a2) / scale) < 1e-9
    assert d1.t == pytest.approx(d2.t, rel=1e-12)


# Validation V18 (README)
@pytest.mark.parametrize("nranks", [1, 2])
def test_restart_is_bit_exact(tmp_path: Path, nranks: int) -> None:
    straight = tmp_path / "straight"
    _small_run(straight, nranks)
    resumed = tmp_path / "resumed"
    resumed.mkdir()
    shutil.copy(straight / "sph.input", resumed / "sph.input")
    shutil.copy(straight / "out001.sph", resumed / "restart.sph")  # the state after 10 steps
    _check(run_exe(resumed, nranks=nranks))
    a = (straight / "out002.sph").read_bytes()
    b = (resumed / "out002.sph").read_bytes()
    assert scio.read_dump(resumed / "out002.sph").nit == 20
    assert a == b


def test_1em_star_builds_and_relaxes(tmp_path: Path) -> None:
    """1em, N=4000, 2 time units: all particles placed, equal masses, star near equilibrium."""
    write_input(tmp_path / "sph.input", n=4000, tf=2.0)
    write_init(tmp_path / "sph.init", "1em")
    _check(run_exe(tmp_path, nranks=2))
    d = scio.read_dump(tmp_path / "out002.sph")
    assert d.n == 4000
    np.testing.assert_allclose(np.asarray(d.am), 1.0 / 4000, rtol=1e-6)
    e = scio.read_energy(tmp_path / "energy.sph")
    assert abs(e["epot"][-1] + 0.75) / 0.75 < 0.03
