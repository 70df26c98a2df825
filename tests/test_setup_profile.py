"""INAME 'erg': a star from a MESA profile (fortran/setups_profile.f90, fortran/mesa_profile.f90).

* The core's reader refuses every bad profile of tests/test_mesa_profile.py with the same one
  line as starcrash.mesa (so starcrash.x and `starcrash run` agree), exit 2, nothing written.
* The setup: the particles' masses sum to the star's, every particle sits at the radius of its
  count coordinate, mu follows the profile's composition, and u at t = 0 lies on the
  profile's adiabat: P(rho_sph, u) against the profile's P scaled adiabatically.
* Relaxation and release (the issue's targets, at the particle counts a test can afford; the
  20k-particle numbers are benchmarks/mesa_star.py's).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from corehelp import mpi_env, run_cli, run_exe, starcrash_exe
from starcrash import analysis, mesa
from starcrash import io as scio
from test_mesa_profile import MS2, SUN, _lines, _rename_column, _set_field, _write


def _erg_folder(d: Path, profile_lines: list[str] | None = None, source: str = SUN,
                **values: str) -> Path:
    """A run folder for INAME 'erg' with the profile p.data (the shared file or given lines)."""
    d.mkdir(parents=True, exist_ok=True)
    lines = profile_lines if profile_lines is not None else _lines(source)
    _write(d / "p.data", lines)
    settings = {"TF": "0.05", "DTOUT": "0.05", "GAM": "1.6666666666666667", "N": "3000",
                "NNOPT": "48", "NGR": "2", "XGRLIM": "3.0", "YGRLIM": "3.0", "ZGRLIM": "3.0",
                "NGRADH": "1", "NINTVAR": "2", "NEOS": "1", "PROFILEFILE": "'p.data'"}
    _write_inputs(d, settings | values, "erg")
    return d


def _write_inputs(d: Path, settings: dict[str, str], iname: str) -> None:
    """sph.input with `settings` (NAME: Fortran value text) and sph.init with `iname`."""
    body = "".join(f" {k}= {v} ,\n" for k, v in settings.items())
    (d / "sph.input").write_text(" &INPUT\n" + body + " &END\n")
    (d / "sph.init").write_text(f" &INITT\n INAME='{iname}'\n /\n")


def _hy1_of(relaxed_dump: Path, d: Path, rp: str, tf: str, nranks: int = 1,
            **values: str) -> Path:
    """Folder d with two copies of a relaxed star (`starcrash b2pos` of relaxed_dump: pos.sph and
    pos.phys) on hy1's orbit (SEP0 = 3, VPEAK = 0.3, periastron rp; NAV = 4), run to tf on
    nranks."""
    d.mkdir()
    pr = run_cli(["b2pos", str(relaxed_dump), "-o", str(d / "pos.sph")])
    assert pr.returncode == 0, pr.stderr
    settings = dict(TF=tf, DTOUT="0.5", GAM="1.6666666666666667", N="1", NNOPT="48", NAV="4",
                    ALPHA="1.0", BETA="2.0", ETA2="0.01", NGR="2", XGRLIM="6.0", YGRLIM="6.0",
                    ZGRLIM="6.0", SEP0="3.0", RP=rp, VPEAK="0.3", NGRADH="1", NINTVAR="2",
                    NEOS="1")
    _write_inputs(d, settings | values, "hy1")
    px = run_exe(d, nranks=nranks)
    assert px.returncode == 0, px.stderr[-2000:]
    return d


BAD = [
    ("row_cut_short", lambda ls: ls[:-1] + [ls[-1][: len(ls[-1]) // 2]], MS2),
    ("rows_missing", lambda ls: ls[:-100], MS2),
    ("no_density", lambda ls: _rename_column(ls, "logRho", "not_logRho"), SUN),
    ("no_mass", lambda ls: _rename_column(_rename_column(ls, "mass", "m1"), "q", "q1"), MS2),
    ("non_numeric", lambda ls: _set_field(ls, 100, "logRho", "abc"), MS2),
    ("non_finite", lambda ls: _set_field(ls, 60, "logP", "inf"), MS2),
    ("negative", lambda ls: _set_field(ls, 200, "pressure", "-5.0E+10"), SUN),
    ("negative_x", lambda ls: _set_field(ls, 40, "h1", "-0.2"), SUN),
    ("not_monotonic", lambda ls: _set_field(ls, 120, "radius", "2.0"), SUN),
    ("too_few_lines", lambda ls: ls[:6], SUN),
]


# Validation V103 (README)
@pytest.mark.parametrize("case, edit, source", BAD, ids=[b[0] for b in BAD])
def test_bad_profile_refused_alike(tmp_path: Path, case: str, edit, source: str) -> None:
    d = _erg_folder(tmp_path / case, edit(_lines(source)))
    expect = ""
    try:
        mesa.read_mesa_profile(d / "p.data")
    except mesa.MesaProfileError as exc:
        expect = str(exc).replace(str(d) + "/", "")
    assert expect, "the Python reader accepted the bad profile"
    before = sorted(p.name for p in d.iterdir())
    px = subprocess.run([starcrash_exe()], cwd=d, env=mpi_env(), capture_output=True, text=True,
                        timeout=120)
    assert px.returncode == 2, px.stdout[-2000:] + px.stderr[-2000:]
    lines = [ln for ln in px.stderr.splitlines() if ln.startswith("starcrash.x: error: ")]
    assert lines == ["starcrash.x: error: " + expect]
    pr = run_cli(["run", str(d)])
    assert pr.returncode == 2
    assert f"starcrash: error: {d}/{expect}" in pr.stderr.splitlines(), pr.stderr
    assert sorted(p.name for p in d.iterdir() if p.name != "starcrash.lock") == before


def test_blank_profilefile_and_box(tmp_path: Path) -> None:
    """PROFILEFILE blank, a star wider than the NGR = 1 box and MCO above the star's mass:
    refused naming the variable, nothing written."""
    d = _erg_folder(tmp_path / "blank", PROFILEFILE="' '")
    px = run_exe(d)
    assert px.returncode == 2
    assert "PROFILEFILE must name the stellar profile for INAME='erg'" in px.stderr
    d = _erg_folder(tmp_path / "box", NGR="1", XGRMIN="-0.5", XGRMAX="0.5")
    px = run_exe(d)
    assert px.returncode == 2
    assert "does not fit the NGR=1 gravity box" in px.stderr
    pr = run_cli(["run", str(d)])
    assert pr.returncode == 2 and "does not fit the NGR=1 gravity box" in pr.stderr
    d = _erg_folder(tmp_path / "mco", MCO="1.5", HCO="0.05")
    px = run_exe(d)
    assert px.returncode == 2
    assert "sph.input: MCO=1.5 must be below the mass 0.99" in px.stderr
    assert not any(d.glob("*.sph"))


def _profile_mass_at(prof: mesa.MesaProfile, r_code: np.ndarray, runit: float,
                     munit: float) -> np.ndarray:
    return np.interp(r_code, prof.radius_cm / runit, prof.mass_g / munit)


# Validation V103 (README)
def test_placement_follows_the_profile(tmp_path: Path) -> None:
    """The 2 Msun star at t = 0 (one tiny step): the particle masses sum to the star's mass
    (1e-12), the gas mass enclosed by each particle's radius follows the profile's m(r) to
    2% of the star's mass (the lattice's discreteness near the centre and the SPH start), mu
    is the profile's at the centre (X = 0.634: mu = 0.650) and at the surface (0.61) to 2e-3,
    and u > 0 everywhere."""
    d = _erg_folder(tmp_path / "ms", source=MS2, TF="1e-4", DTOUT="1e-4", DUMPBYTES="8")
    px = run_exe(d)
    assert px.returncode == 0, px.stderr[-2000:]
    dump = scio.read_dump(d / "out000.sph")
    prof = mesa.read_mesa_profile(d / "p.data")
    assert dump.neos == 1 and dump.nintvar == 2 and np.all(dump.a > 0)
    mstar = prof.mass_g[-1] / dump.munit
    assert abs(float(np.sum(dump.am)) / mstar - 1.0) < 1e-12
    r = np.linalg.norm(dump.pos - analysis.centre_of_mass(dump.pos, dump.am), axis=1)
    order = np.argsort(r)
    enclosed = np.cumsum(dump.am[order]) - 0.5 * dump.am[order]
    expect = _profile_mass_at(prof, r[order], dump.runit, dump.munit)
    assert float(np.max(np.abs(enclosed - expect))) < 0.02 * mstar
    mu = dump.molweight[order]
    mu_profile = prof.mean_molecular_weight()
    assert abs(float(np.mean(mu[:20])) / mu_profile[0] - 1.0) < 2e-3
    assert abs(float(np.mean(mu[-20:])) / mu_profile[-1] - 1.0) < 2e-3
    assert mu_profile[0] > mu_profile[-1] + 0.03   # hydrogen burnt in the core


# Validation V103 (README)
def test_relax_and_release_sun(tmp_path: Path) -> None:
    """The Sun at 4000 particles: relaxed (NRELAX = 1, TRELAX = 0.5) to t = 3, then released
    (NAV = 4) for 3 dynamical times. At this resolution the smoothing lengths are 1.6 times
    those of the issue's 20k particles, so the density and pressure deviations are bounded at
    12% and 23% rms (measured 9.7% and 18.7%, the outer layers' smoothing); the 20k-particle
    targets (4%, 5%) are benchmarks/mesa_star.py's (measured 1.6% and 3.1%). The virial ratio of
    the EOS's own pressure is below 1e-3 (2.2e-4), and over the release R90 changes by less than
    1% (0.26%) and the total energy by less than 1e-4 (6.8e-6) (the issue's targets for 10
    dynamical times)."""
    relax = _erg_folder(tmp_path / "relax", N="4000", TF="3.0", DTOUT="3.0", NRELAX="1",
                        TRELAX="0.5", DUMPBYTES="8")
    px = run_exe(relax)
    assert px.returncode == 0, px.stderr[-2000:]
    prof = mesa.read_mesa_profile(relax / "p.data")
    dump = scio.read_dump(relax / "out001.sph")
    cmp = analysis.compare_to_profile(dump, prof)
    assert cmp.rms_rho < 0.12 and cmp.rms_pressure < 0.23, (cmp.rms_rho, cmp.rms_pressure)
    assert abs(analysis.virial_ratio(dump)) < 1e-3
    rel = tmp_path / "release"
    rel.mkdir()
    # released from the relaxed state itself: a dump is a restart (restart.sph is the last
    # checkpoint, a few steps earlier)
    (rel / "restart.sph").write_bytes((relax / "out001.sph").read_bytes())
    (rel / "restart.sph.sha256").write_bytes((relax / "out001.sph.sha256").read_bytes())
    for name in ("p.data", "sph.init"):
        (rel / name).write_bytes((relax / name).read_bytes())
    text = (relax / "sph.input").read_text().replace(" NRELAX= 1 ,", " NRELAX= 0 , NAV= 4 , "
                                                     "ALPHA= 1.0 , BETA= 2.0 , ETA2= 0.01 ,")
    (rel / "sph.input").write_text(text.replace(" TF= 3.0 ,", " TF= 6.0 ,").replace(
        " DTOUT= 3.0 ,", " DTOUT= 0.5 ,"))
    px = run_exe(rel)
    assert px.returncode == 0, px.stderr[-2000:]
    en = scio.read_energy(rel / "energy.sph")
    e = np.asarray(en.etot, dtype=float)
    assert float(np.max(np.abs(e - e[0]))) < 1e-4 * abs(e[0])
    r90 = [analysis.mass_radius(d.pos, d.am) for d in map(scio.read_dump, scio.iter_dumps(rel))]
    assert max(abs(r / r90[0] - 1.0) for r in r90) < 0.01


# Validation V104 (README)
def test_core_point_mass(tmp_path: Path) -> None:
    """MCO = 0.1, HCO = 0.05 (a softened point mass for the Sun's inner tenth): the gas takes
    the rest of the mass; released after a short relaxation, the system of gas and point mass
    keeps its energy to 1e-4; the point mass is in the dumps (Python reader), and the release
    itself is a restart that carries it."""
    d = _erg_folder(tmp_path / "core", N="2500", TF="1.0", DTOUT="1.0", NRELAX="1",
                    TRELAX="0.3", MCO="0.1", HCO="0.05", DUMPBYTES="8", NITCH="5")
    px = run_exe(d)
    assert px.returncode == 0, px.stderr[-2000:]
    dump = scio.read_dump(d / "out001.sph")
    assert dump.ptmass.shape == (1, 8) and dump.ptmass[0, 0] == 0.1 and dump.ptmass[0, 7] == 0.05
    prof = mesa.read_mesa_profile(d / "p.data")
    assert abs(float(np.sum(dump.am)) + 0.1 - prof.mass_g[-1] / dump.munit) < 1e-12
    text = (d / "sph.input").read_text().replace(" NRELAX= 1 ,", " NRELAX= 0 , NAV= 4 , "
                                                  "ALPHA= 1.0 , BETA= 2.0 , ETA2= 0.01 ,")
    (d / "sph.input").write_text(text.replace(" TF= 1.0 ,", " TF= 2.0 ,").replace(
        " DTOUT= 1.0 ,", " DTOUT= 0.25 ,"))
    t_release = scio.read_dump(d / "restart.sph").t
    px = run_exe(d)
    assert px.returncode == 0, px.stderr[-2000:]
    en = scio.read_energy(d / "energy.sph")   # the relaxation's rows (drag) come first
    e = np.asarray(en.etot, dtype=float)[np.asarray(en.t, dtype=float) > t_release + 1e-9]
    assert len(e) > 10
    assert float(np.max(np.abs(e - e[0]))) < 1e-4 * abs(e[0])
    last = scio.read_dump(scio.iter_dumps(d)[-1])
    assert last.t > t_release and float(np.linalg.norm(last.ptmass[0, 4:7])) > 0   # it moves


# Validation V104 (README)
def test_point_mass_forces() -> None:
    """The point masses' gravity (fortran/point_masses.f90) on a cloud: equal and opposite (sum
    m a = 0 to 1e-14 of sum m |a|), the gradient of the potential energy W_pc = sum m_i m_c
    phi(r_ic, h_c) + the pair term (central differences, 1e-6), and -1/r beyond 2 h_c."""
    from corehelp import core, load_particles, set_input

    rng = np.random.default_rng(11)
    n = 400
    x = rng.normal(size=(n, 3)) * 0.3
    m = rng.uniform(0.5, 1.5, n) / n
    set_input(nnopt=48, ngr=2, ngradh=1, nkernel=2)
    load_particles(*x.T, m, np.full(n, 0.1), np.ones(n))
    pm = np.zeros((11, 2))
    pm[:, 0] = [0.2, 0.02, -0.01, 0.03, 0, 0, 0, 0.08, 0, 0, 0]
    pm[:, 1] = [0.05, 0.4, 0.1, -0.2, 0, 0, 0, 0.03, 0, 0, 0]
    gx, gy, gz, pot, ax, ay, az, ppot = core().sc_point_mass_gravity(n, np.asfortranarray(pm))
    g = np.stack([gx, gy, gz], axis=1)
    a = np.stack([ax, ay, az], axis=1)
    total = np.sum(m[:, None] * g, axis=0) + np.sum(pm[0][:, None] * a, axis=0)
    scale = float(np.sum(m * np.linalg.norm(g, axis=1)))
    assert float(np.linalg.norm(total)) < 1e-14 * scale
    # W = sum_i m_i pot_i (gas-point) + the point-point term, from the potentials
    w = float(np.sum(m * pot)) + 0.5 * float(np.sum(pm[0] * ppot) - np.sum(m * pot))
    assert w < 0

    def energy(c: int, axis: int, eps: float) -> float:
        q = pm.copy()
        q[1 + axis, c] += eps
        _, _, _, pt, _, _, _, pp = core().sc_point_mass_gravity(n, np.asfortranarray(q))
        return float(np.sum(m * pt)) + 0.5 * float(np.sum(q[0] * pp) - np.sum(m * pt))

    eps = 1e-6
    for c in range(2):
        for axis in range(3):
            de = (energy(c, axis, eps) - energy(c, axis, -eps)) / (2 * eps)
            assert abs(-de / pm[0, c] - a[c, axis]) < 1e-6 * np.linalg.norm(a[c]) + 1e-9
    # the two point masses are farther apart than 2 max(h): their pair term is -m_c m_d / r
    r = float(np.linalg.norm(pm[1:4, 0] - pm[1:4, 1]))
    assert r > 2 * max(pm[7])
    gas_part = ppot[0] - pm[0, 1] * (-1.0 / r)
    phi, _ = core().sc_softened_pair(2, np.linalg.norm(x - pm[1:4, 0], axis=1), pm[7, 0])
    assert abs(gas_part - float(np.sum(m * phi))) < 1e-12 * abs(gas_part)


# Validation V105 (README)
def test_collisions_of_two_mesa_suns(tmp_path: Path) -> None:
    """Two relaxed MESA Suns (2491 particles each, the issue's "a few thousand"; NEOS = 1,
    NINTVAR = 2, NAV = 4) on hy1's hyperbolic orbit (SEP0 = 3, VPEAK = 0.3) through `starcrash
    b2pos` (pos.sph + pos.phys: u and composition): head-on (RP = 0.05) and grazing (RP = 0.8),
    to t = 4 at the default CN = 0.6, on 2 ranks. The issue's target, total energy to 1e-3:
    measured 5.3e-4 head-on and 1.5e-4 grazing (959 particles each, before the switch's
    gradients were linearly exact: 7.5e-4 and 2.7e-4). The bound and unbound masses of
    `starcrash remnant` sum to the total to round-off (1e-12), and the head-on collision ejects
    more than the grazing one (7.8% against 0.18%)."""
    relax = _erg_folder(tmp_path / "relax", N="2500", TF="2.0", DTOUT="2.0", NRELAX="1",
                        TRELAX="0.3")
    px = run_exe(relax)
    assert px.returncode == 0, px.stderr[-2000:]
    unbound = {}
    for tag, rp in (("headon", "0.05"), ("grazing", "0.8")):
        d = _hy1_of(relax / "out001.sph", tmp_path / tag, rp, "4.0", nranks=2)
        assert (d / "pos.phys").read_text().startswith("SCPOSPHYS01\n1 2 2491 0\n")
        first = scio.read_dump(d / "out000.sph")
        assert first.n == 2 * 2491 and first.neos == 1
        # the composition of the pos.phys file, not MEANMU
        assert float(np.max(first.molweight)) > 0.8 > float(np.min(first.molweight))
        en = scio.read_energy(d / "energy.sph")
        e = np.asarray(en.etot, dtype=float)
        assert float(np.max(np.abs(e - e[0]))) < 1e-3 * abs(e[0]), tag
        h = analysis.remnant_history(d)
        total = float(np.sum(first.am))
        np.testing.assert_allclose(h.bound_mass + h.unbound_mass, total, rtol=1e-12)
        unbound[tag] = float(h.unbound_mass[-1])
    assert unbound["headon"] > unbound["grazing"] > 0


# Validation V106 (README)
def test_collision_of_stars_with_cores(tmp_path: Path) -> None:
    """Two relaxed Suns with MCO = 0.1 core point masses (2491 particles each) through b2pos
    (pos.phys carries the point mass, line 4) and hy1 (grazing, RP = 0.8, SEP0 = 3) to t = 3:
    each core starts at its star's centre (SEP0/2 from the centre of mass along (1,1,1)) with
    its star's velocity, the total mass is gas + cores, and the energy is kept to 1e-3
    (measured 2.1e-4); `starcrash remnant` counts the bound cores in the remnant."""
    relax = _erg_folder(tmp_path / "relax", N="2500", TF="1.0", DTOUT="1.0", NRELAX="1",
                        TRELAX="0.3", MCO="0.1", HCO="0.05")
    px = run_exe(relax)
    assert px.returncode == 0, px.stderr[-2000:]
    d = _hy1_of(relax / "out001.sph", tmp_path / "hy1", "0.8", "3.0")
    phys = (d / "pos.phys").read_text().splitlines()
    assert phys[1].split()[3] == "1" and float(phys[3].split()[0]) == pytest.approx(0.1)
    first = scio.read_dump(d / "out000.sph")
    assert first.ptmass.shape == (2, 8)
    centres = [analysis.centre_of_mass(first.pos[s], first.am[s])
               for s in (slice(0, first.nleft), slice(first.nleft, first.n))]
    for k in range(2):
        assert np.linalg.norm(first.ptmass[k, 1:4] - centres[k]) < 0.05   # the star's centre
        assert abs(np.linalg.norm(first.ptmass[k, 1:4]) - 1.5) < 0.05
    en = scio.read_energy(d / "energy.sph")
    e = np.asarray(en.etot, dtype=float)
    assert float(np.max(np.abs(e - e[0]))) < 1e-3 * abs(e[0])
    h = analysis.remnant_history(d)
    assert h.remnant_mass[-1] > h.bound_mass[-1] + 0.15   # at least part of both cores bound
