"""Whole runs with the conservative formulation (NGRADH = 1): energy conservation of a blast
and its order in the time step, independence of the rank count, and exact restarts.

The Sedov blast (starcrash.initial.sedov: E = 1 in the centre of a cold uniform sphere) is the
hardest energy test SPH has: the energy moves from a few hot particles to a shock within tens of
steps. With NGRADH = 1 the semi-discrete equations conserve energy exactly (tests/test_gradh.py),
so what is left is the error of the time integration (the variable-step KDK leapfrog of module
integrator), which must fall as the square of the step.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from corehelp import run_exe
from starcrash import initial, inputs
from starcrash import io as scio

REPO = Path(__file__).resolve().parents[1]
SEDOV_INPUT = REPO / "inputs" / "sedov" / "sph.input"


def _sedov(d: Path, n: int, nranks: int = 1, **changes: float | int) -> np.recarray:
    """A Sedov blast of about n particles in folder d with the shipped inputs changed by
    `changes` (NGRADH = 1 unless given); returns its energy.sph."""
    run = dataclasses.replace(inputs.read_input(SEDOV_INPUT), **({"ngradh": 1} | changes))
    p = initial.sedov(n, nnopt=run.nnopt, gam=run.gam, ngradh=run.ngradh, nkernel=run.nkernel)
    initial.write_run(d, *p.arrays(), run)
    proc = run_exe(d, nranks=nranks)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return scio.read_energy(d / "energy.sph")


def _max_drift(en: np.recarray) -> float:
    e = np.asarray(en.etot, dtype=float)
    return float(np.max(np.abs(e - e[0])) / abs(e[0]))


# Validation V80 (README)
def test_sedov_energy_second_order(tmp_path: Path) -> None:
    """4000 particles to t = 0.05 (the violent start of the blast), NAV = 2 with ALPHA = 1,
    BETA = 2: max |dE/E| at CN = 0.3 and 0.15. Measured 3.4e-4 and 8.1e-5 (ratio 4.2; NAV = 4:
    4.5e-4, 1.1e-4); StarCrash 1.0's formulation loses 2-5% here. A ratio >= 3 shows second
    order (first order gives 2)."""
    coarse = _max_drift(_sedov(tmp_path / "cn30", 4000, tf=0.05, cn=0.3))
    fine = _max_drift(_sedov(tmp_path / "cn15", 4000, tf=0.05, cn=0.15))
    assert coarse < 5e-4
    assert fine < coarse / 3.0


# Validation V81 (README)
@pytest.mark.parametrize("nav", [2, 4])
def test_rank_independence(tmp_path: Path, nav: int) -> None:
    """1, 2 and 3 ranks: the energies of every step agree to round-off (1e-10), and so do the
    final positions; the h-density solve of each particle runs on its owner rank in the same
    order whatever the rank count, only the all-reduced force sums differ in their order."""
    runs = {nr: _sedov(tmp_path / f"r{nr}", 2000, nranks=nr, tf=0.02, nav=nav, cn=0.3)
            for nr in (1, 2, 3)}
    e1 = np.asarray(runs[1].etot, dtype=float)
    for nr in (2, 3):
        e = np.asarray(runs[nr].etot, dtype=float)
        assert e.shape == e1.shape
        np.testing.assert_allclose(e, e1, rtol=1e-10)
        d1 = scio.read_dump(sorted((tmp_path / "r1").glob("out*.sph"))[-1])
        dn = scio.read_dump(sorted((tmp_path / f"r{nr}").glob("out*.sph"))[-1])
        np.testing.assert_allclose(np.asarray(dn.pos), np.asarray(d1.pos), rtol=0, atol=1e-10)


# Validation V82 (README)
def test_exact_restart(tmp_path: Path) -> None:
    """NGRADH = 1 with the Cullen-Dehnen switch (NAV = 4), DUMPBYTES = 8: a run resumed from a
    mid-way checkpoint, with its restart.aux (the last DT, div v and alpha_i), writes the same
    dumps, bit for bit, as the uninterrupted run; without restart.aux it does not."""
    changes = dict(nav=4, cn=0.3, dumpbytes=8, nitch=3, dtout=0.005)
    full = tmp_path / "full"
    _sedov(full, 1500, tf=0.02, **changes)
    part = tmp_path / "part"
    _sedov(part, 1500, tf=0.012, **changes)   # its last checkpoint lies before t = 0.012
    assert 0 < scio.read_dump(part / "restart.sph").t < 0.012
    for with_aux in (True, False):
        d = tmp_path / f"resumed_{with_aux}"
        d.mkdir()
        shutil.copy(full / "sph.input", d / "sph.input")
        shutil.copy(part / "restart.sph", d / "restart.sph")
        if with_aux:
            shutil.copy(part / "restart.aux", d / "restart.aux")
        proc = run_exe(d)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        outs = sorted(f.name for f in d.glob("out*.sph"))
        assert len(outs) >= 2
        same = all((d / n).read_bytes() == (full / n).read_bytes() for n in outs)
        assert same == with_aux, (with_aux, outs)
