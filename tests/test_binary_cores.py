"""Corotating and irrotational binaries of stars with core point masses (2cr, 2i1 from a
relaxed MESA Sun with MCO = 0.1, HCO = 0.05 through `starcrash b2pos`: pos.sph + pos.phys).

While a corotating binary relaxes (NRELAX = 2) each core is held at its star's centre: CMADJ
moves it with its star's gas, and the star's mass, centre and net force (hence Omega^2) include
it (fortran/relaxation.f90). At TRELOFF it gets the rigid rotation of the gas; 2i1 gives it its
star's orbital velocity. Code units (G = 1, MUNIT = 1 Msun, RUNIT = 1 Rsun).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from corehelp import run_cli, run_exe
from starcrash import io as scio
from test_binaries import dynamical_drift, last_omega2_before_switch, tidal_omega2
from test_setup_profile import _erg_folder, _write_inputs

#: The dynamical settings of both binaries (NEOS = 1 Suns, grad-h SPH, Cullen-Dehnen AV).
BINARY = dict(GAM="1.6666666666666667", N="1", NNOPT="48", NAV="4", ALPHA="1.0", BETA="2.0",
              ETA2="0.01", NGR="2", XGRLIM="6.0", YGRLIM="6.0", ZGRLIM="6.0", NGRADH="1",
              NINTVAR="2", NEOS="1", SEP0="3.0")


@pytest.fixture(scope="module")
def cored_sun(tmp_path_factory) -> Path:
    """A Sun of 2500 particles with an MCO = 0.1 core relaxed to t = 1, as pos.sph + pos.phys."""
    base = tmp_path_factory.mktemp("cored")
    relax = _erg_folder(base / "relax", N="2500", TF="1.0", DTOUT="1.0", NRELAX="1",
                        TRELAX="0.3", MCO="0.1", HCO="0.05")
    px = run_exe(relax)
    assert px.returncode == 0, px.stderr[-2000:]
    star = base / "star"
    star.mkdir()
    pr = run_cli(["b2pos", str(relax / "out001.sph"), "-o", str(star / "pos.sph")])
    assert pr.returncode == 0, pr.stderr
    return star


def _binary(star: Path, d: Path, iname: str, axes: str = "", **values: str) -> Path:
    """Folder d with two copies of the star (and axes1.sph), run on 2 ranks."""
    d.mkdir()
    for name in ("pos.sph", "pos.phys"):
        (d / name).write_bytes((star / name).read_bytes())
    if axes:
        (d / "axes1.sph").write_text(axes)
    _write_inputs(d, BINARY | values, iname)
    px = run_exe(d, nranks=2)
    assert px.returncode == 0, px.stdout[-2000:] + px.stderr[-2000:]
    (d / "log.txt").write_text(px.stdout)
    return d


def _stars(d: scio.Dump) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(gas mass, gas centre of mass, gas mean velocity) of star 1 and star 2."""
    m = np.asarray(d.am, float)
    x = np.column_stack([d.x, d.y, d.z]).astype(float)
    v = np.column_stack([d.vx, d.vy, d.vz]).astype(float)
    out = []
    for s in (slice(0, d.nleft), slice(d.nleft, d.n)):
        ms = m[s].sum()
        out.append((ms, (m[s, None] * x[s]).sum(0) / ms, (m[s, None] * v[s]).sum(0) / ms))
    return out


# Validation V110 (README)
def test_corotating_binary_with_cores(cored_sun: Path, tmp_path: Path) -> None:
    """2cr of two cored Suns at SEP0 = 3: relaxed (NRELAX = 2) to TRELOFF = 1, then free to
    t = 2. The cores stay at their stars' centres, Omega^2 at the end of relaxation is Kepler's
    for the stars' total masses with the tidal correction, the cores rotate with the gas after
    TRELOFF, and the energy is kept."""
    d = _binary(cored_sun, tmp_path / "2cr", "2cr", TF="2.0", DTOUT="0.5", NRELAX="2",
                TRELAX="0.3", TRELOFF="1.0")
    for k, f in enumerate(sorted(d.glob("out*.sph"))):
        dump = scio.read_dump(f)
        assert dump.ptmass.shape == (2, 8)
        stars = _stars(dump)
        for c in range(2):
            core = dump.ptmass[c]
            # the core of star c (star 1 at -x): at its gas centre (measured <= 1.1e-3 R)
            assert np.linalg.norm(core[1:4] - stars[c][1]) < 3e-3, (f.name, c)
            if float(dump.t) < 1.0:
                assert np.all(core[4:7] == 0)     # held while relaxing
            else:
                # rotating with its star (measured <= 1.1e-2 of the orbital speed 0.41)
                assert np.linalg.norm(core[4:7] - stars[c][2]) < 0.025 * 0.41, (f.name, c)
        if k == 2:   # out002.sph, t = 1.0: the end of relaxation
            end = dump
    # Omega^2 of the relaxation against Kepler + the tidal correction, the cores in the masses
    m = np.concatenate([np.asarray(end.am, float)[:end.nleft], end.ptmass[:1, 0],
                        np.asarray(end.am, float)[end.nleft:], end.ptmass[1:, 0]])
    x = np.concatenate([np.column_stack([end.x, end.y, end.z])[:end.nleft].astype(float),
                        end.ptmass[:1, 1:4],
                        np.column_stack([end.x, end.y, end.z])[end.nleft:].astype(float),
                        end.ptmass[1:, 1:4]])
    _, kepler, corrected = tidal_omega2(x, m, end.nleft + 1)
    omega2 = last_omega2_before_switch((d / "log.txt").read_text())
    # measured 0.54% above (3.3 drag times of relaxation; V33's polytropes: 0.36%)
    assert omega2 == pytest.approx(corrected, rel=1e-2)
    assert abs(corrected / kepler - 1) < 1e-3      # centrally condensed: tides are small
    _, drift = dynamical_drift(scio.read_energy(d / "energy.sph"), 1.0)
    assert drift < 1e-4   # measured 5.8e-6


# Validation V110 (README)
def test_irrotational_binary_with_cores(cored_sun: Path, tmp_path: Path) -> None:
    """2i1 of two cored Suns (axes 1, 0.95, 0.93) at SEP0 = 3, to t = 1: the cores start at
    their stars' centres with their stars' orbital velocity, stay with them, and the energy is
    kept."""
    d = _binary(cored_sun, tmp_path / "2i1", "2i1", TF="1.0", DTOUT="0.5", NRELAX="0",
                axes="  0.1000000E+01  0.9500000E+00  0.9300000E+00\n")
    for f in sorted(d.glob("out*.sph")):
        dump = scio.read_dump(f)
        stars = _stars(dump)
        for c in range(2):
            core = dump.ptmass[c]
            # star 1 at +x (2i1, B27); measured <= 1.9e-3
            assert np.linalg.norm(core[1:4] - stars[c][1]) < 6e-3, (f.name, c)
            # the orbital speed 0.41; measured <= 3.3e-2 of it (each core oscillates in its
            # stretched star)
            assert np.linalg.norm(core[4:7] - stars[c][2]) < 0.06 * 0.41, (f.name, c)
    first = scio.read_dump(d / "out000.sph")
    assert first.ptmass[0, 1] > 1.4 and first.ptmass[1, 1] < -1.4
    en = scio.read_energy(d / "energy.sph")
    e = np.asarray(en.etot, float)
    assert np.max(np.abs(e - e[0])) < 2e-4 * abs(e[0])    # measured 3.1e-5
