"""Whole runs with the energy equation (NINTVAR = 2: u evolved) and gas + radiation (NEOS = 1).

* The Evrard collapse at the default Courant factor CN = 0.6, where the entropy form loses
  2.8e-3 (2000 particles): u with the corrector pass of integrator.correct_energy_rates.
* The reference relaxed 1es star (dyn1es restart, a dump of A) continued with NINTVAR = 2: its
  A becomes u at the same pressure, and the star keeps its energy.
* Units: a gas-only NEOS = 1 polytrope (MUNIT = 0.01 Msun, radiation pressure ~1e-7 of the gas)
  runs as the NEOS = 0 Gamma = 5/3 one in code units.
* 1 and 2 ranks agree to round-off; a DUMPBYTES = 8 restart (the physics record: u, mu) is exact.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np

from conftest import reference_file
from corehelp import run_exe
from starcrash import inputs
from starcrash import io as scio
from test_gradh_runs import _max_drift as _drift
from test_gravity_short_runs import _evrard as evrard_gradh

REPO = Path(__file__).resolve().parents[1]


def _evrard(d: Path, n: int, nranks: int = 1, **changes: float | int) -> np.recarray:
    """The Evrard collapse of tests/test_gravity_short_runs.py with NINTVAR = 2 (unless given)."""
    return evrard_gradh(d, n, nranks=nranks, **({"nintvar": 2} | changes))


# Validation V98 (README)
def test_evrard_energy_equation(tmp_path: Path) -> None:
    """2000 particles, NGR = 2, CN = 0.6, to t = 3: measured 5.3e-4 (the entropy form 2.8e-3);
    bound 1e-3, the issue-20 target for 4-5k particles being 2e-3."""
    en = _evrard(tmp_path, 2000, tf=3.0)
    assert _drift(en) < 1e-3
    assert float(np.max(np.asarray(en.eint, dtype=float))) > 0.5   # it collapsed and bounced
    dump = scio.read_dump(tmp_path / "restart.sph")
    assert dump.nintvar == 2 and dump.neos == 0 and np.all(dump.a > 0)


# Validation V98 (README)
def test_relaxed_star_energy_equation(tmp_path: Path) -> None:
    """dyn1es (the original's relaxed 1es star, NGR = 1, no AV), t = 10 .. 15, NINTVAR = 2:
    measured 4.9e-5 (without the corrector pass 7.1e-3; the entropy form 6.0e-6). Bound 1e-4."""
    d = tmp_path / "dyn"
    d.mkdir()
    run = dataclasses.replace(inputs.read_input(reference_file("dyn1es", "sph.input")),
                              ngradh=1, nintvar=2)
    inputs.write_input(d / "sph.input", run)
    shutil.copy(reference_file("dyn1es", "restart_input_from_1es_out010.sph"), d / "restart.sph")
    proc = run_exe(d)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "A of the dump turned into u" in proc.stdout
    en = scio.read_energy(d / "energy.sph")
    assert float(en.t[-1]) > 14.99
    assert _drift(en) < 1e-4


# Validation V99 (README)
def test_gas_polytrope_matches_entropy_eos(tmp_path: Path) -> None:
    """The 1es setup (Gamma = 5/3, 683 particles) with NEOS = 1 at MUNIT = 0.01 Msun against
    NEOS = 0: P_rad/P_gas ~ 1e-7 at the centre, so every energy of every row agrees to 1e-6 of
    |E| (energy.sph has 7 digits), and the u of the dumps to 1e-6."""
    base = inputs.read_input(reference_file("1es", "sph.input"))
    out = {}
    for neos, munit in ((0, 1.9891e33), (1, 1.9891e31)):
        d = tmp_path / f"neos{neos}"
        d.mkdir()
        run = dataclasses.replace(base, n=1500, tf=0.5, dtout=0.25, gam=5.0 / 3.0, ngradh=1,
                                  nintvar=2, nrelax=0, neos=neos, munit=munit)
        inputs.write_input(d / "sph.input", run)
        (d / "sph.init").write_text(" &INITT\n INAME='1es'\n /\n")
        proc = run_exe(d)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        out[neos] = (scio.read_energy(d / "energy.sph"), scio.read_dump(d / "out002.sph"))
    (e0, d0), (e1, d1) = out[0], out[1]
    assert d1.neos == 1 and np.allclose(d1.molweight, 0.62) and d0.molweight.size == 0
    scale = float(np.max(np.abs(np.asarray(e0.etot, dtype=float))))
    for col in ("etot", "ekin", "eint", "epot"):
        diff = np.asarray(getattr(e0, col), dtype=float) - np.asarray(getattr(e1, col), dtype=float)
        assert float(np.max(np.abs(diff))) < 1e-6 * scale, col
    np.testing.assert_allclose(d1.a, d0.a, rtol=1e-6)


# Validation V100 (README)
def test_ranks_and_exact_restart(tmp_path: Path) -> None:
    """NEOS = 1 (MUNIT = 1 Msun, radiation included) Evrard collapse of 800 particles to t = 1:
    1 and 2 ranks give the same energies to 1e-10; resumed from a mid-way DUMPBYTES = 8
    checkpoint (its physics record holds u and mu) it writes the same dumps bit for bit."""
    changes = dict(neos=1, meanmu=0.6, dumpbytes=8, nitch=3, dtout=0.2, tf=1.0)
    e1 = _evrard(tmp_path / "r1", 800, **changes)
    e2 = _evrard(tmp_path / "r2", 800, nranks=2, **changes)
    np.testing.assert_allclose(np.asarray(e2.etot, dtype=float), np.asarray(e1.etot, dtype=float),
                               rtol=1e-10)
    part = tmp_path / "part"
    _evrard(part, 800, **(changes | {"tf": 0.55}))
    assert 0 < scio.read_dump(part / "restart.sph").t < 0.55
    d = tmp_path / "resumed"
    d.mkdir()
    shutil.copy(tmp_path / "r1" / "sph.input", d / "sph.input")
    for name in ("restart.sph", "restart.aux"):
        shutil.copy(part / name, d / name)
    proc = run_exe(d)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    outs = sorted(f.name for f in d.glob("out*.sph"))
    assert len(outs) >= 2
    assert all((d / n).read_bytes() == (tmp_path / "r1" / n).read_bytes() for n in outs)


def test_restart_refuses_other_physics(tmp_path: Path) -> None:
    """A dump of u (NINTVAR = 2) restarted with NINTVAR = 1: one line naming both, exit != 0."""
    _evrard(tmp_path, 500, tf=0.02, dtout=0.02)
    run = inputs.read_input(tmp_path / "sph.input")
    inputs.write_input(tmp_path / "sph.input", dataclasses.replace(run, nintvar=1, tf=0.05))
    proc = run_exe(tmp_path)
    assert proc.returncode != 0
    assert "restart.sph was written with NEOS=0, NINTVAR=2; sph.input has NEOS=0, NINTVAR=1" \
        in proc.stderr + proc.stdout


def test_irrotational_binary_with_gradh(tmp_path: Path) -> None:
    """inputs/2i1 with NGRADH = 1 (its Omega estimate used to read the grad-h psi before any
    grad-h solve, and crashed) and with NINTVAR = 2 (the estimate then sees the pressure
    A rho^GAM that LFSTART's conversion keeps): both start, with the same Omega and the same
    first energies to 1e-5 (the first row comes after one step, whose integration of A and of u
    differ at second order: measured 2e-6)."""
    rows = {}
    for nintvar in (1, 2):
        d = tmp_path / f"nintvar{nintvar}"
        shutil.copytree(REPO / "inputs" / "2i1", d)
        run = dataclasses.replace(inputs.read_input(d / "sph.input"), tf=0.05, ngradh=1,
                                  nintvar=nintvar)
        inputs.write_input(d / "sph.input", run)
        proc = run_exe(d)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        omega = [ln for ln in proc.stdout.splitlines() if "Omega=" in ln]
        en = scio.read_energy(d / "energy.sph")
        rows[nintvar] = (omega, float(en.etot[0]), float(en.ekin[0]))
    assert rows[1][0] == rows[2][0] and len(rows[1][0]) == 1
    assert abs(rows[1][1] - rows[2][1]) < 1e-5 * abs(rows[1][1])
    assert abs(rows[1][2] - rows[2][2]) < 1e-5 * abs(rows[1][2])
