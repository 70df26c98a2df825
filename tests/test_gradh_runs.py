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
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import reference_file
from corehelp import run_exe
from starcrash import analysis, initial, inputs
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


# Validation V111 (README)
@pytest.mark.parametrize("nav,measured", [(2, 1.65e-4), (4, 1.68e-4)])
def test_sedov_energy_with_the_energy_equation(tmp_path: Path, nav: int, measured: float) -> None:
    """Issue 18's Sedov target: 20k particles (19986), NGRADH = 1, ALPHA = 1, BETA = 2, CN = 0.3,
    to t = 0.15, max |dE/E| <= 2e-4 (Phantom's test tolerance). Met with the energy equation
    (NINTVAR = 2, u evolved with its corrector): 1.65e-4 with NAV = 2 and 1.68e-4 with NAV = 4,
    in about twice the steps (its u/|du/dt| limit); the entropy form takes 119 steps and loses
    9.4e-4 (8.2e-4 with NAV = 4), 2.2e-4 at CN = 0.15."""
    drift = _max_drift(_sedov(tmp_path / "u", 20000, tf=0.15, cn=0.3, nav=nav, nintvar=2))
    assert drift < 2e-4, (drift, measured)


def _peak_offsets(d: Path) -> list[float]:
    """(r_peak/R - 1) at the dumps out001..out003 of a Sedov run: r_peak the maximum of the
    spherically averaged SPH density field (analysis.spherical_density, on a 0.001 R grid)."""
    offsets = []
    for k in (1, 2, 3):
        dump = scio.read_dump(d / f"out{k:03d}.sph")
        big_r = float(initial.sedov_radius(float(dump.t)))
        radii = big_r * np.arange(0.6, 1.3, 0.001)
        prof = analysis.spherical_density(dump.pos, dump.am, dump.hp, radii)
        offsets.append(float(radii[np.argmax(prof)] / big_r - 1.0))
    return offsets


# Validation V113 (README)
@pytest.mark.parametrize("nav,measured", [(2, (-0.036, -0.034, -0.034)),
                                          (4, (-0.043, -0.044, -0.039))])
def test_sedov_density_peak(tmp_path: Path, nav: int, measured: tuple[float, ...]) -> None:
    """Issue 18's shock position: 20k particles (19986), NGRADH = 1, ALPHA = 1, BETA = 2,
    CN = 0.3: the density peak at t = 0.05, 0.10, 0.15 within 5% of R = 1.15167 (E t^2/rho)^(1/5).
    The peak is that of the spherical average of the SPH density field, which is smooth in r;
    the particles' densities averaged in shells of 0.01 (a fifth of h) sample the lattice's
    discrete shells and put the maximum anywhere on the 0.9-1.0 R plateau of the smeared jump
    (-0.8%, -9.6%, -6.3% for the same run). Measured -3.6%, -3.4%, -3.4% (NAV = 2) and -4.3%,
    -4.4%, -3.9% (NAV = 4): the peak lags by 0.3 h of the shocked shell, the width of the
    kernel's smoothing of a jump; StarCrash 1.0's formulation gives -1.6%, -3.6%, -4.2%."""
    _sedov(tmp_path, 20000, tf=0.15, cn=0.3, nav=nav)
    offsets = _peak_offsets(tmp_path)
    assert all(-0.05 < o < 0.0 for o in offsets), (offsets, measured)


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


def _edited(src: Path, dst: Path, **values: str) -> None:
    """Copy the sph.input `src` to `dst` with `values` (sph.input spellings) set."""
    text = src.read_text()
    for name, value in values.items():
        text, count = re.subn(rf"^ {name}= [^,]*", f" {name}= {value}", text, flags=re.M)
        assert count == 1, name
    dst.write_text(text)


def _run(d: Path) -> None:
    proc = run_exe(d)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


def _relaxed(d: Path, star: str, **changes: str) -> tuple[float, float, float]:
    """Relax the reference `star` (1es or 1em) inputs with NGRADH = 1 and `changes` (sph.input
    spellings); (W, virial ratio, (sum m r.g - W)/|W|) of the final state."""
    d.mkdir()
    _edited(reference_file(star, "sph.input"), d / "sph.input",
            **({"SOL": "1000.0 ,\n NGRADH= 1"} | changes))
    shutil.copy(reference_file(star, "sph.init"), d / "sph.init")
    _run(d)
    en = scio.read_energy(d / "energy.sph")
    dump = scio.read_dump(d / "restart.sph")
    m = np.asarray(dump.am, dtype=float)
    rg = float(np.sum(m[:, None] * np.asarray(dump.pos, dtype=float)
                      * np.stack([dump.gx, dump.gy, dump.gz], axis=1)))
    w, t, u = float(en.epot[-1]), float(en.ekin[-1]), float(en.eint[-1])
    # (3(G-1)U + W + 2T)/|W|, the virial ratio of `starcrash run`; GAM = 2 (n = 1)
    return w, (3.0 * u + w + 2.0 * t) / abs(w), (rg - w) / abs(w)


# Validation V115 (README)
def test_switch_starts_from_the_relaxed_flow(tmp_path: Path) -> None:
    """NAV = 4 where the AV comes on only after a relaxation: the 1es inputs (959 particles,
    NGRADH = 1) relaxed (NRELAX = 1) to TRELOFF = 2, then free to t = 2.3. alpha_i starts at
    the switch's alpha_loc of the relaxed star, not at ALPHA = 1: measured mean 3.0e-3, max
    0.027 at t = 2.3 (starting at ALPHA, as before, alpha_i was still 0.86-0.90). Resumed from
    that restart.sph without its restart.aux (no alpha_i), alpha_i starts from alpha_loc again."""
    extra = {"SOL": "1000.0 ,\n NGRADH= 1 ,\n DUMPBYTES= 8 ,\n NITCH= 2", "N": "2000",
             "TF": "2.3", "TRELOFF": "2.0", "NAV": "4", "ALPHA": "1.0", "BETA": "2.0",
             "ETA2": "0.01"}
    d = tmp_path / "relaxed"
    _relaxed(d, "1es", **extra)
    aux = scio.read_restart_aux(d / "restart.aux")
    dump = scio.read_dump(d / "restart.sph")
    assert aux.t == float(dump.t) > 2.2 and aux.alpha is not None
    assert float(np.mean(aux.alpha)) < 0.01 and float(np.max(aux.alpha)) < 0.1, aux.alpha
    resumed = tmp_path / "resumed"
    resumed.mkdir()
    for f in ("restart.sph", "sph.init"):
        shutil.copy(d / f, resumed / f)
    _edited(d / "sph.input", resumed / "sph.input", TF="2.4")
    _run(resumed)
    again = scio.read_restart_aux(resumed / "restart.aux")
    assert again.t > aux.t and again.alpha is not None
    assert float(np.mean(again.alpha)) < 0.01 and float(np.max(again.alpha)) < 0.1, again.alpha


# Validation V117 (README)
def test_switch_in_a_corotating_binary(tmp_path: Path) -> None:
    """Issue 18's shear-flow target on a small corotating binary: two 1em stars (the reference
    inputs with 2000 equal-mass particles, NGRADH = 1, relaxed to t = 10, b2pos), the 2cr
    reference inputs (SEP0 = 3) relaxed in corotation to TRELOFF = 6, then one orbit (to t = 29)
    with ALPHA = 1, BETA = 2 and NAV = 2 or 4 from the same state. The binary is in equilibrium:
    all the entropy the AV adds, sum m (A - A0)/sum m A0, is spurious. Measured NAV = 2 5.3e-4,
    NAV = 4 3.8e-7 (1400 times less; the issue asks for at least 10). Before alpha_i started from
    the relaxed flow at TRELOFF (V115) NAV = 4 began at ALPHA, which cost it most of its gain
    (NAV = 4 with 4000-particle stars: 7.1e-5 against 3.8e-4 of NAV = 2 over two orbits)."""
    star = tmp_path / "star"
    star.mkdir()
    _edited(reference_file("1em", "sph.input"), star / "sph.input", N="2000",
            SOL="1000.0 ,\n NGRADH= 1")
    shutil.copy(reference_file("1em", "sph.init"), star / "sph.init")
    _run(star)
    pair = tmp_path / "pair"
    pair.mkdir()
    subprocess.run([sys.executable, "-m", "starcrash.cli", "b2pos", str(star / "out010.sph"),
                    "-o", str(pair / "pos.sph")], check=True, capture_output=True)
    _edited(reference_file("2cr", "sph.input"), pair / "sph.input", TF="6.0", TRELOFF="6.0",
            DTOUT="1.0", SOL="1000.0 ,\n NGRADH= 1 ,\n DUMPBYTES= 8")
    shutil.copy(reference_file("2cr", "sph.init"), pair / "sph.init")
    _run(pair)
    start = scio.read_dump(pair / "out006.sph")
    m = np.asarray(start.am, dtype=float)
    a0 = np.asarray(start.a, dtype=float)
    gain = {}
    for nav in (2, 4):
        d = tmp_path / f"nav{nav}"
        d.mkdir()
        for f in ("restart.sph", "restart.aux", "sph.init"):
            shutil.copy(pair / f, d / f)
        _edited(pair / "sph.input", d / "sph.input", TF="29.0", NAV=str(nav), ALPHA="1.0",
                BETA="2.0")
        _run(d)
        end = scio.read_dump(d / "out029.sph")
        assert abs(float(end.t) - 29.0) < 0.1
        gain[nav] = float(np.sum(m * (np.asarray(end.a, dtype=float) - a0)) / np.sum(m * a0))
    assert gain[2] > 0 and 0 <= gain[4] < gain[2] / 10.0, gain


# Validation V83 (README)
def test_relaxed_polytropes(tmp_path: Path) -> None:
    """The reference 1es inputs (7803 particles, NNOPT = 48, relaxed to their TF = 10) and 1em
    with 6000 particles and NNOPT = 64 (relaxed to t = 20), NGRADH = 1. The grad-h pressure
    force obeys the virial identity sum m r.a_P = 3 sum m P/rho exactly (tests/test_gradh.py),
    and the gravity of NGRADH = 1 nearly so (sum m r.g - W is what the softening leaves:
    measured -1.8e-5 and -1.8e-7 of W; StarCrash's CIC mesh left 3.2e-3), so what the virial
    ratio keeps is the relaxation not yet finished. The 1em star, a Monte Carlo start, breathes
    while it relaxes: its virial ratio swings through +-1.3e-3 at t = 10 (the reference TF) and
    is damped by NRELAX's drag to 1e-4 at t = 15 and 5e-6 at t = 20. Measured: 1es W -0.749827
    (0.023% from -0.75), virial -1.4e-4 (StarCrash 1.0: -5.6e-4 at t = 3, the original's
    reference run 1.1e-3); 1em W -0.749600 (0.053%), virial 4.9e-6 (StarCrash 1.0's
    formulation at t = 10: W 0.95% off, virial 1.2e-2). The issue's target: 1e-3 for both."""
    w, vir, grav = _relaxed(tmp_path / "1es", "1es")
    assert abs(w / -0.75 - 1) < 1e-3
    assert abs(vir) < 5e-4
    assert abs(grav) < 1e-4
    w, vir, grav = _relaxed(tmp_path / "1em", "1em", N="6000", NNOPT="64", TF="20.0")
    assert abs(w / -0.75 - 1) < 1e-3
    assert abs(vir) < 1e-3
    assert abs(grav) < 1e-4


_UNSOLVABLE = """
import dataclasses, sys
import numpy as np
from starcrash import initial, inputs
run = dataclasses.replace(inputs.read_input(sys.argv[1]), ngradh=1, tf=0.01)
pos = initial.uniform_sphere_lattice(500, 1.0)
pos = np.vstack([pos, [[1.0e5, 0.0, 0.0]]])
n = len(pos)
print(n, flush=True)
m = np.full(n, 1.0 / n); h = np.full(n, 0.2); a = np.full(n, 1.0); z = np.zeros(n)
initial.write_run('.', pos[:, 0], pos[:, 1], pos[:, 2], z, z, z, m, h, a, run)
"""


# Validation V84 (README)
def test_unfindable_h_stops_with_crash_dump(tmp_path: Path) -> None:
    """A particle 10^5 away from a 490-particle sphere (no HMAX): its grad-h h would have to grow
    beyond 10^4 times its last value to find NNOPT weighted neighbours; the run stops (exit 3)
    with one line naming it, and the state is in crash_000001.sph."""
    proc = subprocess.run([sys.executable, "-c", _UNSOLVABLE, str(SEDOV_INPUT)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    far = int(proc.stdout.split()[0])
    assert proc.returncode == 3, proc.stderr[-2000:]
    lines = [ln for ln in proc.stderr.splitlines() if "GRADH" in ln]
    assert len(lines) == 1
    assert f"GRADH: particle {far}: h is beyond 10^4 times its last value" in lines[0]
    assert "crash_000001.sph" in lines[0]
    crash = scio.read_dump(tmp_path / "crash_000001.sph")
    assert crash.n == far and crash.realsize == 8
    assert not (tmp_path / "restart.sph").exists()
