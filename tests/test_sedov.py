"""Sedov-Taylor blast built from arrays (starcrash.initial.sedov, inputs/sedov); write_run checks.

E = 1 in the centre of a cold uniform sphere (rho = 1, radius 1, Gamma = 5/3, no gravity). The
shock radius follows R(t) = xi0 (E t^2 / rho)^(1/5), xi0 = 1.15167. SPH spreads the shock over
a few h: the density maximum lies behind the analytic radius and the outer half-maximum point of
the density jump (the front) just ahead of it; both are compared with R(t) at t = 0.15 and 0.35.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from corehelp import run_exe
from starcrash import analysis, initial, inputs
from starcrash import io as scio

REPO = Path(__file__).resolve().parents[1]
SEDOV = REPO / "inputs" / "sedov"
XI0 = 1.15167


def _check(proc) -> None:
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


def shock_radii(dump: scio.Dump, rho0: float = 1.0, dr: float = 0.01) -> tuple[float, float]:
    """(radius of the density maximum, radius of the outer half maximum) of the shell-averaged
    SPH density profile, in shells of width dr."""
    pos = np.asarray(dump.pos, dtype=float)
    r = np.sqrt(np.sum(pos * pos, axis=1))
    rho = np.asarray(dump.rho, dtype=float)
    edges = np.arange(0.0, r.max() + dr, dr)
    idx = np.digitize(r, edges) - 1
    count = np.bincount(idx, minlength=len(edges) - 1)[: len(edges) - 1]
    total = np.bincount(idx, weights=rho, minlength=len(edges) - 1)[: len(edges) - 1]
    prof = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    rc = 0.5 * (edges[1:] + edges[:-1])
    k = int(np.nanargmax(prof))
    half = 0.5 * (prof[k] + rho0)
    j = k
    while j + 1 < len(prof) and prof[j + 1] > half:
        j += 1
    r_half = rc[j] + (rc[j + 1] - rc[j]) * (prof[j] - half) / (prof[j] - prof[j + 1])
    return float(rc[k]), float(r_half)


# Validation V114 (README)
def test_spherical_density() -> None:
    """analysis.spherical_density: for single particles at r_j = 0.3 and 0 (h = 0.15) against
    the average over the sphere by quadrature in cos(theta) (2e5 midpoints) to 1e-6, and the
    mass, int 4 pi r^2 rho dr = m (trapezoids of 2.5e-5), to 1e-8; inside a uniform FCC
    sphere of density 1 the field is 1 within the SPH estimate's own error (1%)."""
    h = np.array([0.15])
    mu = (np.arange(200000) + 0.5) / 100000 - 1.0
    for rj in (0.3, 0.0):
        pos = np.array([[rj, 0.0, 0.0]])
        for r in (0.05, 0.2, 0.37, 0.449):
            dist = np.sqrt(np.maximum(r * r + rj * rj - 2 * r * rj * mu, 0.0))
            want = 2.0 * np.mean(analysis.kernel_w(dist / h[0]) / h[0] ** 3)
            got = analysis.spherical_density(pos, np.array([2.0]), h, np.array([r]))[0]
            assert abs(got - want) <= 1e-6 * want, (rj, r, got, want)
        r = np.linspace(0.0, 0.7, 28001)
        mass = np.trapezoid(4 * np.pi * r**2 * analysis.spherical_density(
            pos, np.array([2.0]), h, r), r)
        assert abs(mass - 2.0) < 1e-8
    pos = initial.uniform_sphere_lattice(8000, 1.0)
    n = len(pos)
    m = np.full(n, 4.0 * np.pi / 3.0 / n)
    hs = initial.smoothing_lengths(m, np.ones(n), 48)
    prof = analysis.spherical_density(pos, m, hs, np.linspace(0.1, 0.6, 11))
    assert np.max(np.abs(prof - 1.0)) < 0.01, prof


# ---------------------------------------------------------------------------------------------
# Initial conditions
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("lattice", ["fcc", "cubic"])
def test_uniform_sphere_lattice(lattice: str) -> None:
    for n, tol in ((1000, 0.05), (10000, 0.01)):
        pos = initial.uniform_sphere_lattice(n, radius=2.0, lattice=lattice)
        r = np.sqrt(np.sum(pos**2, axis=1))
        assert abs(len(pos) - n) < 0.06 * n  # surface discreteness
        assert r.max() < 2.0 and r.min() > 0  # the centre is a hole
        np.testing.assert_allclose(np.mean(pos, axis=0), 0.0, atol=1e-12)  # symmetric
        # uniform: the count inside r follows (r/R)^3, up to the steps of the lattice shells
        # (measured rms 0.033 and 0.005-0.006)
        rs = np.sort(r)
        frac = np.arange(1, len(rs) + 1) / len(rs)
        assert np.sqrt(np.mean((frac - (rs / 2.0) ** 3) ** 2)) < tol
    with pytest.raises(ValueError, match="lattice"):
        initial.uniform_sphere_lattice(100, lattice="hcp")


def test_sedov_initial_conditions() -> None:
    p = initial.sedov(8000, nnopt=48, energy=1.0, u_cold=1e-6)
    np.testing.assert_allclose(np.sum(p.m), 4 * math.pi / 3, rtol=1e-13)
    h, rho = initial.sph_density(p.x, p.y, p.z, p.m, p.h, 48, passes=0)
    u = p.A * rho ** (2.0 / 3.0) / (2.0 / 3.0)
    # the SPH thermal energy is the blast energy plus the cold gas, exactly
    assert np.sum(p.m * u) == pytest.approx(1.0 + 1e-6 * 4 * math.pi / 3, rel=1e-12)
    hot = u > 1e-3
    r = np.sqrt(p.x**2 + p.y**2 + p.z**2)
    assert 5 < np.count_nonzero(hot) < 100
    assert r[hot].max() < 2 * h[np.argmin(r)]
    # interior density ~1 (lattice + kernel), h near (3 NNOPT m/(32 pi))^(1/3)
    inner = r < 0.7
    assert abs(np.median(rho[inner]) - 1) < 0.03
    h_expect = initial.smoothing_lengths(p.m[:1], 1.0, 48)[0]
    assert abs(np.median(h[inner]) / h_expect - 1) < 0.05


def test_write_run_rejects_bad_arrays(tmp_path: Path) -> None:
    p = initial.sedov(300, nnopt=20)
    run = inputs.RunInput(tf=0.1, gam=5.0 / 3.0, n=p.n, nnopt=20, nav=2, alpha=1.0, beta=2.0,
                          eta2=0.01, ngr=0)
    cases = {
        "h": (dataclasses.replace(p, h=-p.h), "array 'h' must be > 0"),
        "m": (dataclasses.replace(p, m=np.where(np.arange(p.n) == 3, 0.0, p.m)),
              "array 'm' must be > 0"),
        "A": (dataclasses.replace(p, A=-p.A), "array 'A' must be >= 0"),
        "vx": (dataclasses.replace(p, vx=np.full(p.n, np.nan)), "array 'vx' has"),
        "z": (dataclasses.replace(p, z=p.z[:-1]), "array 'z' has length"),
    }
    for name, (bad, msg) in cases.items():
        d = tmp_path / name
        with pytest.raises(initial.InitialConditionError, match=msg) as err:
            initial.write_run(d, *bad.arrays(), run)
        assert "\n" not in str(err.value)
        assert not d.exists()


# ---------------------------------------------------------------------------------------------
# The blast
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sedov_run(tmp_path_factory) -> Path:
    """About 16000 particles, the shipped sph.input, to t = 0.35 on 2 ranks (~25 s)."""
    d = tmp_path_factory.mktemp("sedov")
    run = dataclasses.replace(inputs.read_input(SEDOV / "sph.input"), tf=0.35, dtout=0.05)
    p = initial.sedov(16000, nnopt=run.nnopt, gam=run.gam)
    start = initial.write_run(d, *p.arrays(), run)
    shutil.copy(start, d / "start.sph")
    _check(run_exe(d, nranks=2))
    return d


def _dump_at(d: Path, t: float) -> scio.Dump:
    dumps = [scio.read_dump(f) for f in sorted(d.glob("out*.sph"))]
    best = min(dumps, key=lambda x: abs(x.t - t))
    assert abs(best.t - t) < 0.01
    return best


# Validation V29, V30 (README)
def test_sedov_shock_radius(sedov_run: Path) -> None:
    radii = {}
    for t in (0.15, 0.35):
        dump = _dump_at(sedov_run, t)
        r_an = XI0 * (dump.t**2) ** 0.2
        assert float(initial.sedov_radius(dump.t)) == pytest.approx(r_an, rel=1e-12)
        r_peak, r_front = shock_radii(dump)
        radii[t] = (dump.t, r_front)
        # measured at N = 16000: front/R = 1.039 (t = 0.15), 1.010 (t = 0.35); peak/R = 0.91,
        # 0.93 (shells of 0.01). For N = 8000-32000 the front is 1.00-1.05 R and converges
        # to R from above; the peak is 0.90-0.95 R
        assert abs(r_front / r_an - 1) < 0.06, (t, r_front, r_an)
        assert 0.85 < r_peak / r_an < 1.0, (t, r_peak, r_an)
    # R ~ t^(2/5): an energy-conserving blast (measured slope 0.365 for the front, which
    # approaches R from above, 0.43 for the peak; a momentum-conserving snowplough gives 1/4)
    (t1, r1), (t2, r2) = radii[0.15], radii[0.35]
    slope = math.log(r2 / r1) / math.log(t2 / t1)
    assert abs(slope - 0.4) < 0.07


def test_sedov_energy_and_symmetry(sedov_run: Path) -> None:
    e = scio.read_energy(sedov_run / "energy.sph")
    assert e["t"][-1] == pytest.approx(0.35)
    assert np.all(e["epot"] == 0)  # NGR = 0
    e0 = 1.0 + 1e-6 * 4 * math.pi / 3
    # measured: 5.2% lost by t = 0.35 at every N from 8000 to 32000, most of it while the blast
    # is a few h across (no grad-h terms, README); 0.3% with fixed h and half the Courant factor
    assert abs(e["etot"][-1] - e0) < 0.07 * e0
    assert np.all(e["etot"] < e0 * 1.001)
    # the blast stays centred: momentum is conserved to round-off
    last = _dump_at(sedov_run, 0.35)
    m = np.asarray(last.am, dtype=float)
    p = np.sum(m[:, None] * np.asarray(last.vel, dtype=float), axis=0)
    v2 = np.sum(m * np.sum(np.asarray(last.vel, dtype=float) ** 2, axis=1))
    assert np.max(np.abs(p)) < 1e-6 * math.sqrt(v2 * np.sum(m))
    # the cold gas ahead of the shock (front at 0.78) is still nearly at rest: measured median
    # speed 5e-5 and max 0.05 at r > 0.95 (the surface particles, whose h has grown, reach the
    # shocked shell), against a shock speed dR/dt = 0.87
    r = np.sqrt(np.sum(np.asarray(last.pos, dtype=float) ** 2, axis=1))
    speed = np.sqrt(np.sum(np.asarray(last.vel, dtype=float) ** 2, axis=1))
    outside = r > 0.95
    assert np.count_nonzero(outside) > 100
    assert np.median(speed[outside]) < 1e-3 and np.max(speed[outside]) < 0.1
