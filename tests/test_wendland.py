"""Whole runs with the Wendland kernels (NKERNEL = 1, 2) and a run-time Courant factor (CN).

Dehnen & Aly (2012) show that the cubic spline pairs (particles clump two by two) once its
neighbour number exceeds about 55, while the Wendland kernels are stable at any neighbour
number. The reference 1es star relaxed with NNOPT = 100 shows it: with the spline 89% of the
particles inside r < 0.8 R end closer to their nearest neighbour than half the local spacing
(m/rho)^(1/3); with Wendland C6 or C4 none does (measured; the surface layer, where half the
kernel is empty, is left out). The run's cost is that of the spline (the same lists).
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import reference_file
from corehelp import run_exe
from starcrash import io as scio


def _relaxed(base: Path, nkernel: int, nnopt: int = 100) -> Path:
    """The reference 1es inputs (N = 16000 requested, 7803 particles, relaxation to t = 10)
    with NKERNEL and NNOPT changed, run on 2 ranks in base/k<NKERNEL>."""
    d = base / f"k{nkernel}"
    d.mkdir()
    shutil.copy(reference_file("1es", "sph.init"), d / "sph.init")
    text = reference_file("1es", "sph.input").read_text()
    text = text.replace("NNOPT= 48", f"NNOPT= {nnopt}")
    assert f"NNOPT= {nnopt}" in text
    text = text.replace("&END", f"NKERNEL= {nkernel} , NNMAX= 400 ,\n &END")
    (d / "sph.input").write_text(text)
    proc = run_exe(d, nranks=2)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return d


def _paired_fraction(dump: scio.Dump, rmax: float = 0.8) -> float:
    """Fraction of the particles inside rmax whose nearest neighbour is closer than half the
    local spacing (m/rho)^(1/3)."""
    pos = np.stack([dump.x, dump.y, dump.z], axis=1).astype(float)
    spacing = (np.asarray(dump.am, float) / np.asarray(dump.rho, float)) ** (1 / 3)
    inner = np.nonzero(np.linalg.norm(pos, axis=1) < rmax)[0]
    nearest = np.empty(len(inner))
    for k in range(0, len(inner), 500):
        sel = inner[k:k + 500]
        d2 = np.sum((pos[sel, None, :] - pos[None, :, :]) ** 2, axis=2)
        d2[np.arange(len(sel)), sel] = np.inf
        nearest[k:k + 500] = np.sqrt(d2.min(axis=1))
    return float(np.mean(nearest < 0.5 * spacing[inner]))


@pytest.fixture(scope="module")
def relaxed_nnopt100(tmp_path_factory) -> dict[int, Path]:
    """The run folders of NKERNEL = 0, 1, 2 at NNOPT = 100."""
    base = tmp_path_factory.mktemp("wendland")
    return {nk: _relaxed(base, nk) for nk in (0, 1, 2)}


# Validation V72 (README)
def test_wendland_kernels_do_not_pair(relaxed_nnopt100: dict[int, Path]) -> None:
    paired = {nk: _paired_fraction(scio.read_dump(d / "out010.sph"))
              for nk, d in relaxed_nnopt100.items()}
    assert paired[0] > 0.5, paired     # the spline's pairing instability (measured 0.89)
    assert paired[1] < 0.01, paired    # measured 0
    assert paired[2] < 0.01, paired    # measured 0


# Validation V73 (README)
def test_wendland_c4_star_is_closer_to_the_polytrope(relaxed_nnopt100: dict[int, Path]) -> None:
    """The relaxed C4 star's potential energy against the n = 1 polytrope's -3/4: within 1%
    (measured -0.75547, 0.73%), closer than the paired cubic-spline star at the same
    NNOPT = 100 (-0.76211, 1.6%)."""
    w = {nk: float(scio.read_energy(d / "energy.sph")["epot"][-1])
         for nk, d in relaxed_nnopt100.items()}
    assert abs(w[2] + 0.75) / 0.75 < 0.01, w
    assert abs(w[2] + 0.75) < abs(w[0] + 0.75), w


# Validation V74 (README)
def test_courant_factor_scales_the_time_step(tmp_path: Path) -> None:
    """CN: the first step of the same start with CN = 0.3 is half that with the default 0.6
    (DT = CN x the smallest particle time scale; 0.3 and 0.6 differ by exactly a factor 2 in
    binary, so the 8-byte T of out000.sph halves exactly)."""
    times = {}
    for cn in ("", "CN= 0.3 ,"):
        d = tmp_path / f"cn{len(cn)}"
        d.mkdir()
        shutil.copy(reference_file("1es", "sph.init"), d / "sph.init")
        text = reference_file("1es", "sph.input").read_text()
        text = re.sub(r"\bN= *16000", "N= 2000", re.sub(r"TF= *10\.0", "TF= 1.0", text))
        text = text.replace("&END", f"DUMPBYTES= 8 , {cn}\n &END")
        (d / "sph.input").write_text(text)
        proc = run_exe(d)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        times[cn] = float(scio.read_dump(d / "out000.sph").t)
    assert times["CN= 0.3 ,"] == 0.5 * times[""] > 0
