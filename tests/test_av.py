"""Artificial viscosities NAV = 1, 2, 3 (spec §5), the entropy half step (§8.2), AV time step.

* The AV forces conserve momentum and angular momentum to round-off, and the viscous power is
  exactly the AV heating: sum m v . a_AV + sum m rho^(G-1) dA/dt / (G-1) = 0.
* dA/dt >= 0 (> 0 in a converging flow, = 0 in an expanding one); A is constant with NAV = 0
  and never decreases in a run with AV; dA/dt = 0 for Gamma = 1 (spec §11 B28).
* An illegal NAV is refused before the run starts (starcrash.x and `starcrash run`).
* Runs on 1 and 2 ranks agree to round-off with every NAV (spec §11 B4: the local list slot).
* The restart of the original's relaxed star with Monaghan AV (reference dyn1es_av2).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import reference_file
from corehelp import core, load_particles, run_cli, run_exe, set_input, write_init, write_input
from starcrash import initial, inputs
from starcrash import io as scio

GAM = 5.0 / 3.0
AV = dict(alpha=1.0, beta=2.0, eta2=0.01)



def _check(proc) -> None:
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


def _cloud(n: int = 2000, seed: int = 7):
    """A random cloud with random masses, h and A, and a random converging velocity field."""
    rng = np.random.default_rng(seed)
    x, y, z = rng.normal(size=(3, n)) * 0.5
    h = 0.08 + 0.1 * rng.random(n)
    m = rng.uniform(0.5, 1.5, n) / n
    a = rng.uniform(0.5, 1.0, n)
    v = -np.stack([x, y, z]) + 0.3 * rng.normal(size=(3, n))
    return x, y, z, m, h, a, v


def _forces(nav: int, x, y, z, m, h, a, v):
    """Hydro accelerations (and dA/dt for NAV > 0) of the cloud, and the densities."""
    n = len(x)
    set_input(nnopt=48, nnmax=400, gam=GAM, nav=nav, nrelax=0, ngr=0, **AV)
    load_particles(x, y, z, m, h, a, v=v)
    core().sc_nene(n, 1)
    rho, _ = core().sc_rhos(n)
    acc = np.array(core().sc_hydro(n))
    da = core().sc_adots(n) if nav > 0 else np.zeros(n)
    return acc, np.asarray(da), rho


# Validation V20 (README)
@pytest.mark.parametrize("nav", [1, 2, 3])
def test_av_forces_conserve_momentum_and_angular_momentum(nav: int) -> None:
    x, y, z, m, h, a, v = _cloud()
    acc, _, _ = _forces(nav, x, y, z, m, h, a, v)
    acc0, _, _ = _forces(0, x, y, z, m, h, a, v)
    ax, ay, az = acc
    scale = np.sum(m * np.sqrt(ax**2 + ay**2 + az**2))
    av_part = np.sum(m * np.sqrt(np.sum((acc - acc0) ** 2, axis=0)))
    assert av_part > 0.2 * scale, "the AV must be a sizeable part of the force in this flow"
    p = np.array([np.sum(m * ax), np.sum(m * ay), np.sum(m * az)])
    tq = np.array([np.sum(m * (y * az - z * ay)), np.sum(m * (z * ax - x * az)),
                   np.sum(m * (x * ay - y * ax))])
    # pairwise antisymmetric terms along r_ij: round-off only (measured ~1e-17)
    assert np.all(np.abs(p) < 1e-13 * scale), p / scale
    assert np.all(np.abs(tq) < 1e-13 * scale), tq / scale


# Validation V21 (README)
@pytest.mark.parametrize("nav", [1, 2, 3])
def test_av_heating_equals_viscous_power(nav: int) -> None:
    """Kinetic energy removed by the AV force = thermal energy added through dA/dt (spec §5.0)."""
    x, y, z, m, h, a, v = _cloud(seed=11)
    acc, da, rho = _forces(nav, x, y, z, m, h, a, v)
    acc0, _, _ = _forces(0, x, y, z, m, h, a, v)
    power = np.sum(m * np.sum(v * (acc - acc0), axis=0))
    heating = np.sum(m * rho ** (GAM - 1.0) * da) / (GAM - 1.0)
    assert power < 0 < heating
    assert abs(power + heating) < 1e-12 * heating


# Validation V22 (README)
@pytest.mark.parametrize("nav", [1, 2, 3])
def test_entropy_grows_in_converging_flow(nav: int) -> None:
    x, y, z, m, h, a, _ = _cloud(seed=5)
    r = np.stack([x, y, z])
    _, da, _ = _forces(nav, x, y, z, m, h, a, -r)
    assert np.all(da >= 0)
    # every pair approaches (r_ij . v_ij = -r_ij^2): every particle with a neighbour heats
    n = len(x)
    set_input(nnopt=48, nnmax=400, gam=GAM, nav=nav, nrelax=0, ngr=0, **AV)
    load_particles(x, y, z, m, h, a, v=-r)
    nn, _ = core().sc_nene(n, 1)
    assert np.all(da[nn > 1] > 0)
    # an expanding flow (v = r) is not heated at all
    _, da_exp, _ = _forces(nav, x, y, z, m, h, a, r)
    assert np.all(da_exp == 0)


# Validation V22 (README)
def test_isothermal_gamma_one_has_no_entropy_rate() -> None:
    """B28: for GAM = 1 the original left ADOT at its old value; here dA/dt = 0."""
    x, y, z, m, h, a, v = _cloud(seed=3)
    n = len(x)
    _, da, _ = _forces(2, x, y, z, m, h, a, v)
    assert np.max(da) > 0
    # same particles (ADOT now nonzero in the core), Gamma = 1 set behind the validation
    set_input(nnopt=48, nnmax=400, gam=1.0, nav=2, nrelax=0, ngr=0, **AV)
    core().sc_nene(n, 1)
    core().sc_rhos(n)
    assert np.all(np.asarray(core().sc_adots(n)) == 0)


def _small_sphere(tmp: Path, nav: int, tf: float, n: int = 1200, dtout: float = -5,
                  dumpbytes: int = 8) -> Path:
    """A small Sedov sphere with a slab (x > 0.3) moving into it: shocks; no gravity."""
    p = initial.sedov(n, nnopt=40, energy=0.5)
    vx = np.where(p.x > 0.3, -1.0, 0.0)  # a slab moving into the rest: a shock at once
    run = inputs.RunInput(tf=tf, dtout=dtout, gam=GAM, n=p.n, nnopt=40, nav=nav, ngr=0,
                          nrelax=0, dumpbytes=dumpbytes, nitch=1000, **(AV if nav else {}))
    initial.write_run(tmp, p.x, p.y, p.z, vx, p.vy, p.vz, p.m, p.h, p.A, run)
    return tmp


# Validation V22 (README)
def test_entropy_constant_without_av_and_growing_with_av(tmp_path: Path) -> None:
    for nav in (0, 2):
        d = _small_sphere(tmp_path / f"nav{nav}", nav, tf=0.2)
        a0 = np.asarray(scio.read_dump(d / "restart.sph").a)
        _check(run_exe(d, nranks=2))
        dumps = sorted(d.glob("out*.sph"))
        assert len(dumps) >= 2
        prev = a0
        for f in dumps:
            dump = scio.read_dump(f)
            a = np.asarray(dump.a)
            if nav == 0:
                assert np.array_equal(a, a0), f.name  # exactly: no entropy update without AV
                assert np.all(np.asarray(dump.adot) == 0)
            else:
                assert np.all(a >= prev), f.name      # dA >= 0 in every step
            prev = a
        if nav == 2:
            assert np.max(prev / a0) > 10  # the shock heats the cold gas strongly


# Validation V23 (README)
@pytest.mark.parametrize("nav", [1, 2, 3])
def test_one_and_two_ranks_agree_with_av(tmp_path: Path, nav: int) -> None:
    """B4: the rank-local list slot in the AV loops; results independent of the rank count."""
    out = []
    for nranks in (1, 2):
        d = _small_sphere(tmp_path / f"r{nranks}", nav, tf=0.15, dtout=-1000)
        _check(run_exe(d, nranks=nranks))
        out.append(scio.read_dump(d / "out001.sph"))  # out000: after step 1; out001: at TF
    d1, d2 = out
    assert d1.nit == d2.nit >= 10
    for name in ("x", "y", "z", "vx", "vy", "vz", "a", "adot", "rho", "hp"):
        a1, a2 = np.asarray(getattr(d1, name)), np.asarray(getattr(d2, name))
        scale = max(np.max(np.abs(a1)), 1e-30)
        assert np.max(np.abs(a1 - a2)) < 1e-9 * scale, name


# ---------------------------------------------------------------------------------------------
# NAV outside 0..3 is refused before anything runs
# ---------------------------------------------------------------------------------------------


def _bad_nav_folder(tmp_path: Path, nav: int, restart: bool) -> Path:
    d = tmp_path / f"nav{nav}_{'restart' if restart else 'new'}"
    d.mkdir()
    write_input(d / "sph.input", n=1000, tf=0.5, nav=nav, nrelax=0, **AV)
    if restart:
        shutil.copy(reference_file("dyn1es", "restart_input_from_1es_out010.sph"),
                    d / "restart.sph")
        (d / "restart.sph").chmod(0o644)
    else:
        write_init(d / "sph.init", "1es")
    return d


def _error_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if "error" in ln.lower()]
    assert len(lines) == 1, text
    return lines[0]


@pytest.mark.parametrize("restart", [False, True])
@pytest.mark.parametrize("nav", [-1, 5])
def test_illegal_nav_refused(tmp_path: Path, nav: int, restart: bool) -> None:
    d = _bad_nav_folder(tmp_path, nav, restart)
    before = sorted(p.name for p in d.iterdir())
    for proc, text in ((p := run_exe(d, nranks=2), p.stdout + p.stderr),
                       (q := run_cli(["run", str(d)]), q.stderr)):
        assert proc.returncode == 2, proc.stdout + proc.stderr
        line = _error_line(text)
        assert "sph.input" in line and f"NAV={nav}" in line, line
        assert sorted(p.name for p in d.iterdir()) == before  # nothing written


def test_illegal_nav_refused_by_python_api(tmp_path: Path) -> None:
    with pytest.raises(inputs.InputError, match="NAV=5"):
        inputs.validate(inputs.RunInput(tf=1.0, gam=GAM, n=10, nnopt=10, nav=5), "sph.input")
    p = initial.sedov(300, nnopt=20)
    run = inputs.RunInput(tf=0.1, gam=GAM, n=p.n, nnopt=20, nav=7, ngr=0)
    with pytest.raises(inputs.InputError, match="sph.input: NAV=7"):
        initial.write_run(tmp_path / "bad", *p.arrays(), run)
    assert not (tmp_path / "bad").exists()


# ---------------------------------------------------------------------------------------------
# The original's star with Monaghan AV (reference dyn1es_av2)
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dyn_av2(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("dyn_av2")
    shutil.copy(reference_file("dyn1es_av2", "sph.input"), d / "sph.input")
    shutil.copy(reference_file("dyn1es", "restart_input_from_1es_out010.sph"), d / "restart.sph")
    (d / "restart.sph").chmod(0o644)
    _check(run_exe(d, nranks=2))
    return d


# Validation V24 (README)
def test_dyn1es_av2_energy_drift(dyn_av2: Path) -> None:
    e = scio.read_energy(dyn_av2 / "energy.sph")
    assert e["t"][-1] == pytest.approx(15.0)
    drift = abs(e["etot"][-1] - e["etot"][0]) / abs(e["etot"][0])
    # the original: 9.5e-5 over the same 5 time units; we measure 6.5e-5
    assert drift < 1e-4


# Validation V25, V26 (README)
def test_dyn1es_av2_final_state_close_to_original(dyn_av2: Path) -> None:
    ours = scio.read_dump(dyn_av2 / "out015.sph")
    ref = scio.read_dump(reference_file("dyn1es_av2", "out015.sph"))
    start = scio.read_dump(reference_file("dyn1es", "restart_input_from_1es_out010.sph"))
    no_av = scio.read_dump(reference_file("dyn1es", "out015.sph"))
    assert ours.n == ref.n == 7803 and ours.t == pytest.approx(ref.t)

    def rms(d1, d2, key: str) -> float:
        return float(np.sqrt(np.mean(np.sum((getattr(d1, key) - getattr(d2, key)) ** 2, axis=1))))

    # positions (R = 1): measured 1.5e-4; the star moves by 5e-3 from the start and the run
    # without AV ends 5.5e-3 away from the AV run, so 1e-3 separates "same physics" from not
    assert rms(ours, ref, "pos") < 1e-3
    assert rms(start, ref, "pos") > 3e-3 and rms(no_av, ref, "pos") > 3e-3
    # velocities: measured 7e-4 rms against an rms speed of 1.5e-3 (the star oscillates
    # around equilibrium, the phase of the small oscillations differs slightly); no-AV: 4.3e-3
    assert rms(ours, ref, "vel") < 1.5e-3
    # entropy: the AV heats by up to 1.7%; measured max relative difference 3.3e-4
    a_ours, a_ref, a0 = (np.asarray(d.a, dtype=float) for d in (ours, ref, start))
    assert np.max(np.abs(a_ours - a_ref) / a_ref) < 2e-3
    m = np.asarray(ref.am, dtype=float)
    heat_ours, heat_ref = np.sum(m * (a_ours - a0)), np.sum(m * (a_ref - a0))
    assert heat_ref > 0 and abs(heat_ours - heat_ref) < 0.05 * heat_ref  # measured 0.3%


# Validation V26 (README)
def test_dyn1es_av2_energies_close_to_original(dyn_av2: Path) -> None:
    ours = scio.read_energy(dyn_av2 / "energy.sph")
    ref = scio.read_energy(reference_file("dyn1es_av2", "energy.sph"))
    # U at the end: measured 1.5e-5 relative
    assert abs(ours["eint"][-1] - ref["eint"][-1]) < 1e-4 * ref["eint"][-1]
    # W differs by a constant 0.5% offset (GRAVSELF = 1 removes the mesh self-energy, README);
    # its change over the run agrees: measured 3.6e-4 vs 3.9e-4
    dw_ours = ours["epot"][-1] - ours["epot"][0]
    dw_ref = ref["epot"][-1] - ref["epot"][0]
    assert abs(dw_ours - dw_ref) < 0.25 * abs(dw_ref)
    assert abs(ours["epot"][-1] - ref["epot"][-1]) < 6e-3 * abs(ref["epot"][-1])
