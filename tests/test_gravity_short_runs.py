"""Whole self-gravitating runs with the gravity of NGRADH = 1 (fortran/gravity_short.f90):
energy conservation of the Evrard collapse and independence of the rank count.

With NGRADH = 1 both the hydrodynamics (tests/test_gradh.py) and the gravity
(tests/test_gravity_short.py) are minus the gradient of the energy the code reports, so what is
left is the time integration and, with NGR = 2, the mesh following the particles (its long-range
part changes by its error when the box changes). StarCrash 1.0's formulation loses 3.6e-2 of the
energy in the Evrard collapse (gravity 5.0e-2 of it), NGRADH = 1 with the CIC mesh 7.4e-2.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np

from conftest import reference_file
from corehelp import run_exe
from starcrash import initial, inputs
from starcrash import io as scio

REPO = Path(__file__).resolve().parents[1]
EVRARD_INPUT = REPO / "inputs" / "evrard" / "sph.input"


def _evrard(d: Path, n: int, nranks: int = 1, **changes: float | int) -> np.recarray:
    """The Evrard collapse of about n particles with the shipped inputs (NGR = 2, Monaghan AV)
    and NGRADH = 1, changed by `changes`; returns its energy.sph."""
    run = dataclasses.replace(inputs.read_input(EVRARD_INPUT), **({"ngradh": 1} | changes))
    p = initial.evrard(n, nnopt=run.nnopt, gam=run.gam, ngradh=run.ngradh, nkernel=run.nkernel)
    initial.write_run(d, *p.arrays(), run)
    proc = run_exe(d, nranks=nranks)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return scio.read_energy(d / "energy.sph")


# Validation V88 (README)
def test_evrard_energy(tmp_path: Path) -> None:
    """2000 particles, NGR = 2, CN = 0.3, to t = 3 (collapse, bounce, the shock moving out).
    Measured max |dE/E| 5.9e-4; the issue's target, for 4-5k particles, is 2e-3 (5000 particles
    reach 7.4e-4, benchmarks/energy_budget.py); the bound here is 1e-3."""
    en = _evrard(tmp_path, 2000, tf=3.0, cn=0.3)
    e = np.asarray(en.etot, dtype=float)
    drift = float(np.max(np.abs(e - e[0])) / abs(e[0]))
    assert drift < 1e-3
    # the collapse happened: the thermal energy rose more than tenfold from u0 M = 0.05
    assert float(np.max(np.asarray(en.eint, dtype=float))) > 0.5


# Validation V88 (README)
def test_relaxed_star_energy(tmp_path: Path) -> None:
    """The reference dyn1es restart (the original's relaxed 1es star, NGR = 1, no AV) with
    NGRADH = 1, t = 10 .. 15: the issue's target |dE/E| <= 1e-5, measured 6.0e-6 (StarCrash
    1.0's formulation and mesh: 9.7e-5 in the original, 7.3e-5 here)."""
    d = tmp_path / "dyn"
    d.mkdir()
    run = dataclasses.replace(inputs.read_input(reference_file("dyn1es", "sph.input")), ngradh=1)
    inputs.write_input(d / "sph.input", run)
    shutil.copy(reference_file("dyn1es", "restart_input_from_1es_out010.sph"), d / "restart.sph")
    proc = run_exe(d)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    en = scio.read_energy(d / "energy.sph")
    t = np.asarray(en.t, dtype=float)
    e = np.asarray(en.etot, dtype=float)
    assert t[0] < 10.1 and t[-1] > 14.99
    assert float(np.max(np.abs(e - e[0])) / abs(e[0])) < 1e-5


# Validation V89 (README)
def test_rank_independence(tmp_path: Path) -> None:
    """1, 2 and 3 ranks: every step's energies agree to round-off (1e-10) and so do the final
    positions. The mesh part is the same bits on any ranks (gravity_fft); the pair sums of each
    owner run in the same order, only their all-reduced sums differ in order."""
    runs = {nr: _evrard(tmp_path / f"r{nr}", 1500, nranks=nr, tf=0.3, dtout=0.3)
            for nr in (1, 2, 3)}
    e1 = np.asarray(runs[1].etot, dtype=float)
    d1 = scio.read_dump(sorted((tmp_path / "r1").glob("out*.sph"))[-1])
    for nr in (2, 3):
        e = np.asarray(runs[nr].etot, dtype=float)
        assert e.shape == e1.shape
        np.testing.assert_allclose(e, e1, rtol=1e-10)
        dn = scio.read_dump(sorted((tmp_path / f"r{nr}").glob("out*.sph"))[-1])
        np.testing.assert_allclose(np.asarray(dn.pos), np.asarray(d1.pos), rtol=0, atol=1e-10)


# Validation V89 (README)
def test_exact_restart_with_gravity(tmp_path: Path) -> None:
    """DUMPBYTES = 8: the collapse resumed from a mid-way checkpoint with its restart.aux writes
    the same dumps, bit for bit, as the uninterrupted run (the gravity of NGRADH = 1 keeps no
    state between steps: its boxes, splits and pairs come from the positions and h alone)."""
    changes = dict(cn=0.3, dumpbytes=8, nitch=3, dtout=0.05)
    full = tmp_path / "full"
    _evrard(full, 1000, tf=0.3, **changes)
    part = tmp_path / "part"
    _evrard(part, 1000, tf=0.17, **changes)   # its last checkpoint lies before t = 0.17
    assert 0 < scio.read_dump(part / "restart.sph").t < 0.17
    d = tmp_path / "resumed"
    d.mkdir()
    shutil.copy(full / "sph.input", d / "sph.input")
    shutil.copy(part / "restart.sph", d / "restart.sph")
    shutil.copy(part / "restart.aux", d / "restart.aux")
    proc = run_exe(d)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    outs = sorted(f.name for f in d.glob("out*.sph"))
    assert len(outs) >= 2
    assert all((d / name).read_bytes() == (full / name).read_bytes() for name in outs)
