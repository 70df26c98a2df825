"""Evrard (1988) collapse from arrays (starcrash.initial, inputs/evrard); initial-condition API.

The collapse runs with the shipped inputs/evrard/sph.input (Monaghan AV, NGR = 2) at about 4000
particles to t = 1.6, through the bounce. The 1D high-resolution solution has the kinetic energy
peak 0.45 at t = 0.88, the thermal energy peak 1.76 at t = 1.07 and the potential minimum -2.54 at
t = 1.05; low-resolution 3D SPH gives lower, broader peaks at about the same times.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from corehelp import mpi_env, run_cli, run_exe
from starcrash import initial, inputs
from starcrash import io as scio

REPO = Path(__file__).resolve().parents[1]
EVRARD = REPO / "inputs" / "evrard"


def _check(proc) -> None:
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


# ---------------------------------------------------------------------------------------------
# Pieces of the initial conditions
# ---------------------------------------------------------------------------------------------


def test_stretch_to_profile_gives_evrard_mass_profile() -> None:
    pos = initial.uniform_sphere_lattice(8000)
    new = initial.stretch_to_profile(pos, 1.0, exponent=-1.0)
    r_old = np.sqrt(np.sum(pos**2, axis=1))
    r = np.sqrt(np.sum(new**2, axis=1))
    np.testing.assert_allclose(r, r_old**1.5, rtol=1e-12)
    # directions are kept
    np.testing.assert_allclose(new / r[:, None], pos / r_old[:, None], atol=1e-12)
    # enclosed mass fraction M(r) = r^2 for rho = 1/(2 pi r), within the steps of the lattice
    # shells (measured max 0.023, rms 0.004 at N = 8000)
    rs = np.sort(r)
    frac = np.arange(1, len(rs) + 1) / len(rs)
    assert np.max(np.abs(frac - rs**2)) < 0.03
    assert np.sqrt(np.mean((frac - rs**2) ** 2)) < 0.01
    # the numerical inversion of a mass-fraction function gives the same
    new2 = initial.stretch_to_profile(pos, 1.0, mass_fraction=lambda x: x**2)
    np.testing.assert_allclose(new2, new, atol=1e-6)


def test_smoothing_lengths_hold_nnopt_in_2h() -> None:
    m = np.full(5, 1e-3)
    rho = np.array([0.1, 1.0, 2.0, 5.0, 10.0])
    h = initial.smoothing_lengths(m, rho, 48)
    # mass in a sphere of radius 2h = NNOPT particle masses
    np.testing.assert_allclose(4 * math.pi / 3 * (2 * h) ** 3 * rho, 48 * m, rtol=1e-13)
    with pytest.raises(ValueError, match="rho"):
        initial.smoothing_lengths(m, -rho, 48)


def test_evrard_initial_conditions() -> None:
    p = initial.evrard(4000, nnopt=48)
    assert 3900 < p.n < 4100
    np.testing.assert_allclose(np.sum(p.m), 1.0, rtol=1e-13)
    r = np.sqrt(p.x**2 + p.y**2 + p.z**2)
    assert r.max() < 1.0 and r.min() > 0
    assert np.all(p.vx == 0) and np.all(p.vy == 0) and np.all(p.vz == 0)
    # U = sum m A rho^(G-1)/(G-1) = 0.05 exactly with the SPH density the core computes
    h, rho = initial.sph_density(p.x, p.y, p.z, p.m, p.h, 48, passes=0)
    np.testing.assert_allclose(h, p.h)
    u_tot = np.sum(p.m * p.A * rho ** (2.0 / 3.0)) / (2.0 / 3.0)
    assert u_tot == pytest.approx(0.05, rel=1e-12)
    # the SPH density follows 1/(2 pi r) between the smoothed centre and the surface
    mid = (r > 0.3) & (r < 0.7)
    ratio = rho[mid] * 2 * math.pi * r[mid]
    assert abs(np.median(ratio) - 1) < 0.05


# ---------------------------------------------------------------------------------------------
# The collapse
# ---------------------------------------------------------------------------------------------


def _start_energies(dump: scio.Dump) -> tuple[float, float, float]:
    m = np.asarray(dump.am, dtype=float)
    w = 0.5 * float(np.sum(m * np.asarray(dump.grpot)))
    gm1 = dump.gam - 1
    u = float(np.sum(m * np.asarray(dump.a) * np.asarray(dump.rho) ** gm1)) / gm1
    t = 0.5 * float(np.sum(m * np.sum(np.asarray(dump.vel, dtype=float) ** 2, axis=1)))
    return w, t, u


@pytest.fixture(scope="module")
def evrard_run(tmp_path_factory) -> Path:
    """About 4000 particles, the shipped sph.input, to t = 1.6 on 2 ranks (~15 s)."""
    d = tmp_path_factory.mktemp("evrard")
    run = dataclasses.replace(inputs.read_input(EVRARD / "sph.input"), tf=1.6)
    p = initial.evrard(4000, nnopt=run.nnopt, gam=run.gam)
    start = initial.write_run(d, *p.arrays(), run)
    shutil.copy(start, d / "start.sph")  # restart.sph is overwritten by the checkpoints
    _check(run_exe(d, nranks=2))
    return d


def test_evrard_start_state(evrard_run: Path) -> None:
    w, t, u = _start_energies(scio.read_dump(evrard_run / "start.sph"))
    # W = -2/3 for the continuous profile; measured -0.662 (lattice + mesh)
    assert w == pytest.approx(-2.0 / 3.0, rel=0.02)
    assert u == pytest.approx(0.05, rel=1e-6)
    assert t < 1e-3  # only the first half kick (measured 3.6e-4)


# Validation V27 (README)
def test_evrard_energy_conserved_through_bounce(evrard_run: Path) -> None:
    e = scio.read_energy(evrard_run / "energy.sph")
    assert e["t"][-1] == pytest.approx(1.6)
    e0 = e["etot"][0]
    assert e0 == pytest.approx(0.05 - 2.0 / 3.0, rel=0.02)
    dev = np.max(np.abs(e["etot"] - e0)) / abs(e0)
    # measured 3.4% (N = 4000; 3.1% at N = 16000): the entropy SPH of StarCrash has no grad-h
    # terms, so h changing by 5x at the bounce does not conserve energy exactly (README)
    assert dev < 0.05


# Validation V28 (README)
def test_evrard_peak_times(evrard_run: Path) -> None:
    e = scio.read_energy(evrard_run / "energy.sph")
    t = e["t"]
    ik, iu, iw = np.argmax(e["ekin"]), np.argmax(e["eint"]), np.argmin(e["epot"])
    # measured at N = 4000: T_max 0.33 at 0.86, U_max 1.42 at 1.10, W_min -2.14 at 1.09
    assert abs(t[ik] - 0.88) < 0.06
    assert abs(t[iu] - 1.07) < 0.08
    assert abs(t[iw] - 1.05) < 0.08
    assert t[ik] < t[iw] <= t[iu] + 0.02
    # heights: lower than 1D, but the right size
    assert 0.25 < e["ekin"][ik] < 0.46
    assert 1.1 < e["eint"][iu] < 1.8
    assert -2.6 < e["epot"][iw] < -1.9


def test_make_evrard_script_and_cli_run(tmp_path: Path) -> None:
    """The shipped script builds a folder that `starcrash run` continues (tiny N, short TF)."""
    short = tmp_path / "short.input"
    run = dataclasses.replace(inputs.read_input(EVRARD / "sph.input"), tf=0.4, dtout=0.1)
    inputs.write_input(short, run)
    d = tmp_path / "run"
    proc = subprocess.run([sys.executable, str(EVRARD / "make_evrard.py"), "--n", "600",
                           "--input", str(short), str(d)],
                          env=mpi_env(), capture_output=True, text=True, timeout=300)
    _check(proc)
    assert (d / "restart.sph").exists() and inputs.read_input(d / "sph.input").tf == 0.4
    start = scio.read_dump(d / "restart.sph")
    assert start.t == 0 and start.nit == 0 and start.nav == 2
    _check(run_cli(["run", str(d)], nranks=2))
    e = scio.read_energy(d / "energy.sph")
    assert e["t"][-1] == pytest.approx(0.4) and len(e["t"]) > 2


# Validation V31 (README)
def test_run_arrays_equals_write_run_plus_starcrash_x(tmp_path: Path) -> None:
    """run_arrays (in-process) and write_run + starcrash.x give the same bytes (1 rank)."""
    run = dataclasses.replace(inputs.read_input(EVRARD / "sph.input"), tf=0.3, dtout=0.1,
                              dumpbytes=8)
    p = initial.evrard(600, nnopt=run.nnopt)
    summary = initial.run_arrays(tmp_path / "py", *p.arrays(), run)
    assert summary.t == pytest.approx(0.3) and summary.npart == p.n and summary.nit > 3
    initial.write_run(tmp_path / "exe", *p.arrays(), run, dumpbytes=8)
    _check(run_exe(tmp_path / "exe", nranks=1))
    a = (tmp_path / "py" / "out003.sph").read_bytes()
    b = (tmp_path / "exe" / "out003.sph").read_bytes()
    assert a == b
