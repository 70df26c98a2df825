"""Binaries and collisions: the ten two-star setups, corotating relaxation, irrotational and
hyperbolic orbits, BIOUT and the two-star parts of ENOUT, the gravity-box modes.

Spec §6.1 and §6.6 (box modes, off-grid particles), §8.4 / §8.5 / §8.7 (CMADJ, RELAX, the
relaxation-off switch), §9.4 and §9.7-§9.11 (setups, pos.sph, axes files), §10.2 / §10.3
(ENOUT, BIOUT) and the sane fixes of §11 B9, B10, B12, B15, B20, B24. Code units (G = 1).

Where a number of StarCrash 1.0 is the target, it comes from ../shared/reference (README there):
the 2cs and 2cr runs (Omega^2 at the end of relaxation, dynamical energy drift 4.8e-5 and
2.8e-5) and hy1_ngr2 (the centre-of-mass orbit before contact). Setups that need relaxed stars
use the example folders inputs/<iname> (pos.sph: a relaxed 1es star of 1961 particles).
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from conftest import reference_file
from corehelp import comm_handle, core, run_exe, set_input, write_init, write_input
from starcrash import io as scio

REPO = Path(__file__).resolve().parents[1]
INPUTS = REPO / "inputs"
SQ3 = np.sqrt(3.0)

#: Gravity box of the reference binaries (±2.7 × ±2.7 × ±1.3) and a wider one for q < 1.
BOX = dict(xgrmin=-2.7, xgrmax=2.7, ygrmin=-2.7, ygrmax=2.7, zgrmin=-1.3, zgrmax=1.3,
           xgrlim=2.7, ygrlim=2.7, zgrlim=1.3)
QBOX = dict(BOX, xgrmin=-3.2, xgrmax=3.2, ygrmin=-3.2, ygrmax=3.2, xgrlim=3.2, ygrlim=3.2)



def _check(proc) -> None:
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


def _text(raw: bytes | str) -> str:
    return (raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)).strip()


# ------------------------------------------------------------------------------------------
# Analytic helpers
# ------------------------------------------------------------------------------------------


def secondary_radius(gam: float, q: float, rns: float = 1.0) -> float:
    """R2 = RNS q^((G-2)/(3G-4)): the polytropic mass-radius relation at equal K (§9.8)."""
    return rns * q ** ((gam - 2.0) / (3.0 * gam - 4.0))


def impact_parameter(mt: float, rp: float, vinf: float) -> float:
    """b = sqrt(rp^2 + 2 M_T rp / v_inf^2) (§9.10)."""
    return float(np.sqrt(rp**2 + 2.0 * mt * rp / vinf**2))


def kepler_separation(t: np.ndarray, mt: float, rp: float, vinf: float, r0: float) -> np.ndarray:
    """Separation on the Kepler hyperbola (periastron rp, speed at infinity vinf, total mass mt)
    that starts at r0 approaching at t = 0: r = a(e cosh H - 1), n t = e sinh H - H - M0."""
    a = mt / vinf**2
    e = 1.0 + rp / a
    n = np.sqrt(mt / a**3)
    h0 = -np.arccosh((r0 / a + 1.0) / e)
    mean = e * np.sinh(h0) - h0 + n * np.asarray(t, dtype=float)
    h = np.arcsinh(mean / e)
    for _ in range(60):
        h = h - (e * np.sinh(h) - h - mean) / (e * np.cosh(h) - 1.0)
    return a * (e * np.cosh(h) - 1.0)


def orbit_elements(dr: np.ndarray, dv: np.ndarray, m1: float, m2: float) -> tuple:
    """Two-body energy E = mu v^2/2 - m1 m2/r, angular momentum |L| and periastron r_p of the
    relative orbit (rows of dr, dv)."""
    mt, mu = m1 + m2, m1 * m2 / (m1 + m2)
    r = np.linalg.norm(dr, axis=-1)
    en = 0.5 * mu * np.sum(dv**2, axis=-1) - m1 * m2 / r
    ell = mu * np.linalg.norm(np.cross(dr, dv), axis=-1)
    a = mt * mu / (2.0 * en)
    e = np.sqrt(1.0 + 2.0 * en * ell**2 / (mu**3 * mt**2))
    return en, ell, a * (e - 1.0)


def tidal_omega2(x: np.ndarray, m: np.ndarray, nleft: int) -> tuple[float, float, float]:
    """Kepler M_tot/a^3, and its quadrupole (tidal) correction
    Omega^2 = (M/a^3)(1 + 3/(2a^2)(Q1xx/M1 + Q2xx/M2)), Q_xx = sum m (2x^2 - y^2 - z^2) about
    each star's centre; returns (a, Kepler, corrected)."""
    stars = []
    for sl in (slice(0, nleft), slice(nleft, len(m))):
        mm, xx = m[sl], x[sl]
        mass = mm.sum()
        c = (mm[:, None] * xx).sum(axis=0) / mass
        r = xx - c
        qxx = np.sum(mm * (2 * r[:, 0] ** 2 - r[:, 1] ** 2 - r[:, 2] ** 2))
        stars.append((mass, c, qxx))
    a = float(np.linalg.norm(stars[0][1] - stars[1][1]))
    kep = (stars[0][0] + stars[1][0]) / a**3
    corr = kep * (1.0 + 1.5 / a**2 * (stars[0][2] / stars[0][0] + stars[1][2] / stars[1][0]))
    return a, kep, corr


def velocity_gradient(x: np.ndarray, v: np.ndarray, m: np.ndarray) -> tuple:
    """Mass-weighted least-squares fit v - V = (x - C) G over one star; returns (C, V, G) with
    G[j, k] = dv_k/dx_j. The z vorticity is G[0, 1] - G[1, 0]."""
    c = (m[:, None] * x).sum(axis=0) / m.sum()
    vc = (m[:, None] * v).sum(axis=0) / m.sum()
    w = np.sqrt(m)[:, None]
    g, *_ = np.linalg.lstsq((x - c) * w, (v - vc) * w, rcond=None)
    return c, vc, g


def last_omega2_before_switch(log: str) -> float:
    """Omega^2 = mean of the two FCM/XCM of the last RELAX before 'MAIN: relaxation off'."""
    head = log.split("MAIN: relaxation off")[0]
    vals = re.findall(r"CDRAG: FCM/XCM=\s*(\S+)\s+(\S+)", head)
    assert vals, "no CDRAG line in the log"
    return 0.5 * (float(vals[-1][0]) + float(vals[-1][1]))


def dynamical_drift(energy: np.recarray, treloff: float) -> tuple[float, float]:
    """(E_end - E_0)/|E_0| and max |E - E_0|/|E_0| over the rows after the switch at TRELOFF
    (the first row with t >= TRELOFF is still the relaxed state, §8.7)."""
    t, e = np.asarray(energy["t"]), np.asarray(energy["etot"])
    i0 = int(np.argmax(t >= treloff)) + 1
    dyn = e[i0:]
    e0 = abs(dyn[0])
    return float((dyn[-1] - dyn[0]) / e0), float(np.max(np.abs(dyn - dyn[0])) / e0)


def dump_arrays(d: scio.Dump) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    pos = np.column_stack([d.x, d.y, d.z]).astype(float)
    vel = np.column_stack([d.vx, d.vy, d.vz]).astype(float)
    acc = np.column_stack([d.vxdot, d.vydot, d.vzdot]).astype(float)
    return pos, vel, acc, np.asarray(d.am, dtype=float)


# ------------------------------------------------------------------------------------------
# In-process setup builds (INIT only, no iteration)
# ------------------------------------------------------------------------------------------


@dataclass
class Built:
    n: int
    nleft: int
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    m: np.ndarray
    h: np.ndarray
    a: np.ndarray
    nn: np.ndarray

    def star(self, s: int) -> slice:
        return slice(0, self.nleft) if s == 1 else slice(self.nleft, self.n)

    def com(self, s: int) -> np.ndarray:
        sl = self.star(s)
        return (self.m[sl, None] * self.pos[sl]).sum(axis=0) / self.m[sl].sum()

    def comv(self, s: int) -> np.ndarray:
        sl = self.star(s)
        return (self.m[sl, None] * self.vel[sl]).sum(axis=0) / self.m[sl].sum()

    def mass(self, s: int) -> float:
        return float(self.m[self.star(s)].sum())


@contextmanager
def _cwd(d: Path) -> Iterator[None]:
    old = Path.cwd()
    os.chdir(d)
    try:
        yield
    finally:
        os.chdir(old)


def start(d: Path, iname: str, **over) -> tuple[int, str]:
    """sc_start of a new run with setup `iname` in folder d; returns (ierr, message)."""
    with _cwd(d):
        set_input(**over)
        ierr, msg = core().sc_start(comm_handle(), iname, "")
        core().sc_finish()
    return int(ierr), _text(msg)


def build(d: Path, iname: str, **over) -> Built:
    """Run the setup `iname` in folder d in-process (SETUPxxx + LFSTART) and return the state."""
    with _cwd(d):
        set_input(**over)
        ierr, msg = core().sc_start(comm_handle(), iname, "")
        try:
            assert ierr == 0, _text(msg)
            n, nleft = core().sc_npart()
            p = core().sc_get_particles(n)
        finally:
            core().sc_finish()
    pos = np.column_stack(p[0:3])
    vel = np.column_stack(p[3:6])
    acc = np.column_stack(p[10:13])
    return Built(int(n), int(nleft), pos, vel, acc, p[6], p[7], p[8], p[14])


def copy_inputs(name: str, dest: Path, *files: str) -> Path:
    """Copy the named files of inputs/<name> into dest (created)."""
    dest.mkdir(parents=True, exist_ok=True)
    for f in files:
        shutil.copyfile(INPUTS / name / f, dest / f)
    return dest


def kpoly(gam: float, amns: float = 1.0, rns: float = 1.0) -> float:
    rhotab, k, ierr, msg = core().sc_poly(1.0 / (gam - 1.0), amns, rns, 10000)
    assert ierr == 0, msg
    return float(k)


def _common_checks(b: Built, n1: int, n2: int, m1: float, m2: float, sep: np.ndarray) -> None:
    assert (b.n, b.nleft) == (n1 + n2, n1)
    assert b.mass(1) == pytest.approx(m1, rel=1e-12)
    assert b.mass(2) == pytest.approx(m2, rel=1e-12)
    mt = b.m.sum()
    # system centre of mass at the origin, the separation vector C2 - C1 as placed
    np.testing.assert_allclose((b.m[:, None] * b.pos).sum(axis=0) / mt, 0.0, atol=1e-12)
    np.testing.assert_allclose(b.com(2) - b.com(1), sep, atol=1e-12)
    assert np.all(np.isfinite(b.h)) and np.all(b.h > 0)
    assert np.all(np.isfinite(b.a)) and np.all(b.a > 0)
    assert np.all(np.isfinite(b.vel)) and np.all(np.isfinite(b.acc))


# The builds run without gravity (NGR = 0) where the setup does not need it: they check the
# placement, and then the star velocities are exactly those set (hydro forces conserve each
# isolated star's momentum).
COROT = dict(nrelax=2, trelax=1.0, sep0=3.0, ngr=0, tf=1.0)


# Validation V40 (README)
def test_build_2cs(tmp_path: Path) -> None:
    b = build(tmp_path, "2cs", n=2000, **COROT)
    n1 = core().sc_setup1es_count(2000, 2.0, 1.0, 1.0)
    _common_checks(b, n1, n1, 1.0, 1.0, np.array([3.0, 0, 0]))
    # star 2 is star 1 moved by SEP0 along x (§9.7), h from the lattice rule, A = K
    np.testing.assert_allclose(b.pos[n1:] - b.pos[:n1], [[3.0, 0, 0]] * n1, atol=1e-13)
    np.testing.assert_allclose(b.h, (48 / (4 * n1)) ** 0.3333, rtol=1e-14)
    np.testing.assert_allclose(b.a, kpoly(2.0), rtol=1e-14)


# Validation V40 (README)
def test_build_2cm(tmp_path: Path) -> None:
    b = build(tmp_path, "2cm", n=500, **COROT)
    _common_checks(b, 500, 500, 1.0, 1.0, np.array([3.0, 0, 0]))
    np.testing.assert_allclose(b.m, 1.0 / 500, rtol=1e-12)
    np.testing.assert_allclose(b.pos[500:] - b.pos[:500], [[3.0, 0, 0]] * 500, atol=1e-13)
    np.testing.assert_array_equal(b.h[500:], b.h[:500])   # OPTHP2 on the single star, copied
    assert 0.8 * 48 < np.mean(b.nn) < 1.25 * 48


# Validation V40 (README)
def test_build_2cr_from_pos(tmp_path: Path) -> None:
    copy_inputs("2cr", tmp_path, "pos.sph")
    pos = scio.read_pos(tmp_path / "pos.sph")
    b = build(tmp_path, "2cr", n=16000, **COROT)   # N of sph.input is ignored (§9.7)
    _common_checks(b, pos.n, pos.n, pos.total_mass, pos.total_mass, np.array([3.0, 0, 0]))
    # each copy is the pos.sph star, centred, moved to -+SEP0/2
    p = pos.pos - (pos.am[:, None] * pos.pos).sum(axis=0) / pos.total_mass
    np.testing.assert_allclose(b.pos[: pos.n], p - [1.5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(b.pos[pos.n:], p + [1.5, 0, 0], atol=1e-12)
    np.testing.assert_array_equal(b.h[: pos.n], pos.hp)
    np.testing.assert_array_equal(b.a[pos.n:], pos.a)


# Validation V40, V62 (README)
@pytest.mark.parametrize("gam", [5.0 / 3.0, 2.0])
def test_build_2qs(tmp_path: Path, gam: float) -> None:
    q, sep = 0.5, 3.0
    b = build(tmp_path, "2qs", n=2000, gam=gam, qdar=q, **COROT)
    n1 = core().sc_setup1es_count(2000, gam, 1.0, 1.0)
    s, _ = core().sc_lattice_spacing(2000, 1.0)
    r2 = secondary_radius(gam, q)
    assert b.nleft == n1
    _common_checks(b, n1, b.n - n1, 1.0, q, np.array([sep, 0, 0]))
    # star 1 at -q SEP0/(1+q), star 2 at +SEP0/(1+q) (both centred, §9.8)
    np.testing.assert_allclose(b.com(1), [-q * sep / (1 + q), 0, 0], atol=1e-12)
    # star 2 is a lattice of the same spacing cut at R2 (R2 = 1.26 for G = 5/3, 1 for G = 2)
    r = np.linalg.norm(b.pos[n1:] - b.com(2), axis=1)
    assert r2 - 1.5 * s < r.max() < r2 + 0.01 * s
    assert b.n - n1 == pytest.approx(n1 * r2**3, rel=0.1)
    # equal K: A of star 1 for both; one h for all
    np.testing.assert_allclose(b.a, kpoly(gam), rtol=1e-14)
    np.testing.assert_allclose(b.h, (48 / (4 * n1)) ** 0.3333, rtol=1e-14)


# Validation V40, V62 (README)
def test_build_2qm(tmp_path: Path) -> None:
    q, sep, gam, n = 0.5, 3.0, 5.0 / 3.0, 600
    b = build(tmp_path, "2qm", n=n, gam=gam, qdar=q, **COROT)
    n2 = int(q * n)
    _common_checks(b, n, n2, 1.0, q, np.array([sep, 0, 0]))
    np.testing.assert_allclose(b.m, 1.0 / n, rtol=1e-12)          # M2/n2 = AMNS/N
    r2 = secondary_radius(gam, q)
    r = np.linalg.norm(b.pos[n:] - b.com(2), axis=1)
    assert 0.85 * r2 < r.max() < r2 + 1e-12
    np.testing.assert_allclose(b.a, kpoly(gam), rtol=1e-14)
    # B9: each star's h from its own particles (OPTHP2 / OPTHP3 passes): both stars end near
    # NNOPT neighbours, and the bigger, thinner star 2 has the larger h
    for sl in (b.star(1), b.star(2)):
        assert 0.8 * 48 < np.mean(b.nn[sl]) < 1.25 * 48
    assert np.median(b.h[n:]) > np.median(b.h[:n])


# Validation V40 (README)
def test_build_2qr_uses_file_counts(tmp_path: Path) -> None:
    copy_inputs("2qr", tmp_path, "pos.sph", "pos2.sph")
    p1, p2 = scio.read_pos(tmp_path / "pos.sph"), scio.read_pos(tmp_path / "pos2.sph")
    # B10: an N that disagrees with pos.sph does not matter; B12: star 2 at +SEP0/(1+q)
    b = build(tmp_path, "2qr", n=100, qdar=0.5, **COROT)
    q = p2.total_mass / p1.total_mass
    _common_checks(b, p1.n, p2.n, p1.total_mass, p2.total_mass, np.array([3.0, 0, 0]))
    np.testing.assert_allclose(b.com(1), [-q * 3.0 / (1 + q), 0, 0], atol=1e-12)
    np.testing.assert_allclose(b.com(2), [3.0 / (1 + q), 0, 0], atol=1e-12)


# Validation V40 (README)
def test_build_2i1(tmp_path: Path) -> None:
    copy_inputs("2i1", tmp_path, "pos.sph", "axes1.sph")
    pos = scio.read_pos(tmp_path / "pos.sph")
    ax = np.loadtxt(tmp_path / "axes1.sph")
    b = build(tmp_path, "2i1", n=pos.n, ngr=1, sep0=3.0, nrelax=0, tf=1.0, **BOX)
    # star 1 at +SEP0/2 (B27), both stars stretched by axes1.sph
    _common_checks(b, pos.n, pos.n, pos.total_mass, pos.total_mass, np.array([-3.0, 0, 0]))
    p = pos.pos - (pos.am[:, None] * pos.pos).sum(axis=0) / pos.total_mass
    np.testing.assert_allclose(b.pos[: pos.n] - b.com(1), p * ax, atol=1e-12)
    np.testing.assert_allclose(b.pos[pos.n:] - b.com(2), p * ax, atol=1e-12)


# Validation V40 (README)
def test_build_2iq(tmp_path: Path) -> None:
    copy_inputs("2iq", tmp_path, "pos.sph", "pos2.sph", "axes1.sph", "axes2.sph")
    p1, p2 = scio.read_pos(tmp_path / "pos.sph"), scio.read_pos(tmp_path / "pos2.sph")
    b = build(tmp_path, "2iq", n=5, ngr=1, sep0=3.0, qdar=0.5, nrelax=0, tf=1.0, **QBOX)
    q = p2.total_mass / p1.total_mass
    _common_checks(b, p1.n, p2.n, p1.total_mass, p2.total_mass, np.array([3.0, 0, 0]))
    np.testing.assert_allclose(b.com(1), [-q * 3.0 / (1 + q), 0, 0], atol=1e-12)
    ax2 = np.loadtxt(tmp_path / "axes2.sph")
    c2 = p2.pos - (p2.am[:, None] * p2.pos).sum(axis=0) / p2.total_mass
    np.testing.assert_allclose(b.pos[p1.n:] - b.com(2), c2 * ax2, atol=1e-12)


HYP = dict(ngr=0, nrelax=0, trelax=0.0, sep0=3.5, rp=0.5, vpeak=0.3, tf=1.0)


# Validation V40 (README)
@pytest.mark.parametrize("iname", ["hy1", "hyq"])
def test_build_hyperbolic(tmp_path: Path, iname: str) -> None:
    """§9.10: separation SEP0 on the diagonal, total momentum 0, orbital energy mu v_inf^2/2 and
    angular momentum mu b v_inf."""
    files = ("pos.sph",) if iname == "hy1" else ("pos.sph", "pos2.sph")
    copy_inputs(iname, tmp_path, *files)
    p1 = scio.read_pos(tmp_path / "pos.sph")
    p2 = scio.read_pos(tmp_path / files[-1])
    b = build(tmp_path, iname, n=p1.n, **HYP)
    m1, m2 = p1.total_mass, p2.total_mass
    _common_checks(b, p1.n, p2.n, m1, m2, 3.5 * np.ones(3) / SQ3)
    np.testing.assert_allclose((b.m[:, None] * b.vel).sum(axis=0), 0.0, atol=1e-12)
    dr, dv = b.com(1) - b.com(2), b.comv(1) - b.comv(2)
    en, ell, rperi = orbit_elements(dr, dv, m1, m2)
    mt, mu = m1 + m2, m1 * m2 / (m1 + m2)
    assert en == pytest.approx(0.5 * mu * 0.3**2, rel=1e-9)
    assert ell == pytest.approx(mu * impact_parameter(mt, 0.5, 0.3) * 0.3, rel=1e-9)
    assert rperi == pytest.approx(0.5, rel=1e-9)
    assert np.dot(dr, dv) < 0    # approaching


def test_setup_errors_name_the_file_and_field(tmp_path: Path) -> None:
    """Missing or malformed pos.sph / axes1.sph and bad &INPUT values: one clear message."""
    ierr, msg = start(tmp_path, "2cr", n=1000, **COROT)
    assert ierr != 0 and "pos.sph" in msg and "cannot open" in msg
    shutil.copyfile(INPUTS / "2cr" / "pos.sph", tmp_path / "pos.sph")
    ierr, msg = start(tmp_path, "2i1", n=1000, ngr=1, sep0=3.0, **BOX)
    assert ierr != 0 and "axes1.sph" in msg
    good = (tmp_path / "pos.sph").read_text().splitlines()
    bad = list(good)
    bad[7] = bad[7][:40] + " x.yz " + bad[7][46:]
    (tmp_path / "pos.sph").write_text("\n".join(bad) + "\n")
    ierr, msg = start(tmp_path, "2cr", n=1000, **COROT)
    assert ierr != 0 and "pos.sph: line 8" in msg
    (tmp_path / "pos.sph").write_text("\n".join(good[:20]) + "\n")
    ierr, msg = start(tmp_path, "2cr", n=1000, **COROT)
    assert ierr != 0 and "pos.sph" in msg and "ends after 19" in msg
    ierr, msg = start(tmp_path, "2qs", n=1000, gam=1.3, qdar=0.5, **COROT)
    assert ierr != 0 and "GAM" in msg and "illegal gamma" in msg
    ierr, msg = start(tmp_path, "2qm", n=1000, qdar=1.5, **COROT)
    assert ierr != 0 and "QDAR" in msg
    ierr, msg = start(tmp_path, "2cs", n=1000, **dict(COROT, sep0=0.0))
    assert ierr != 0 and "SEP0" in msg
    shutil.copyfile(INPUTS / "hy1" / "pos.sph", tmp_path / "pos.sph")
    ierr, msg = start(tmp_path, "hy1", n=1000, **dict(HYP, sep0=0.3))
    assert ierr != 0 and "SEP0" in msg and "RP" in msg


def test_pos_reader_free_format_and_trailing_n(tmp_path: Path) -> None:
    """pos.sph written with spaces (not the fixed columns) and with the manual's trailing N line
    reads the same; B24: the sixth header field (YGRLIM from the original b2pos) is not TRELAX."""
    pos = scio.read_pos(reference_file("2cr", "pos.sph"))
    shutil.copyfile(reference_file("2cr", "pos.sph"), tmp_path / "pos.sph")
    fixed = build(tmp_path, "2cr", n=1, **COROT)
    rows = [f"{pos.n} {pos.nnopt} {pos.hmin!r} {pos.hmax!r} {pos.gam!r} 1.5"]
    rows += [" ".join(repr(float(v)) for v in r)
             for r in np.column_stack([pos.x, pos.y, pos.z, pos.am, pos.hp, pos.rho, pos.a])]
    (tmp_path / "pos.sph").write_text("\n".join(rows) + f"\n{pos.n}\n")
    free = build(tmp_path, "2cr", n=1, **COROT)
    np.testing.assert_allclose(free.pos, fixed.pos, atol=2e-7)
    np.testing.assert_array_equal(free.nleft, pos.n)
    (tmp_path / "pos.sph").write_text("\n".join(rows) + "\n" + rows[-1] + "\n")
    ierr, msg = start(tmp_path, "2cr", n=1, **COROT)
    assert ierr != 0 and "more lines than the header N" in msg


# ------------------------------------------------------------------------------------------
# Corotating binaries against StarCrash 1.0 (2cs, 2cr reference runs)
# ------------------------------------------------------------------------------------------


def _reference_run(tmp_path_factory, name: str, *files: str) -> tuple[Path, str]:
    d = tmp_path_factory.mktemp(name)
    for f in ("sph.input", "sph.init", *files):
        shutil.copy(reference_file(name, f), d / f)
    proc = run_exe(d, nranks=2)
    _check(proc)
    (d / "log.txt").write_text(proc.stdout)
    return d, proc.stdout


@pytest.fixture(scope="module")
def run_2cs(tmp_path_factory) -> tuple[Path, str]:
    """The reference 2cs inputs: N=8000 lattice, SEP0=3, NRELAX=2 to TRELOFF=2, TF=4."""
    return _reference_run(tmp_path_factory, "2cs")


@pytest.fixture(scope="module")
def run_2cr(tmp_path_factory) -> tuple[Path, str]:
    """The reference 2cr inputs and pos.sph (the relaxed 1es star, 2 x 7803 particles)."""
    return _reference_run(tmp_path_factory, "2cr", "pos.sph")


def _initial_positions(path: Path) -> np.ndarray:
    """t = 0 positions from an out000.sph written after the first step (x0 = x1 - DT v1/2,
    v1/2 = v3/2 - DT a1, DT = T): see test_setups.initial_positions."""
    pos, vel, acc, _ = dump_arrays(d := scio.read_dump(path))
    t = float(d.t)
    return pos - t * (vel - t * acc)


# Validation V63 (README)
def test_2cs_placement_matches_original(tmp_path: Path) -> None:
    """The 2cs particles are the original's (lattice, masses, copy, shift), particle by particle."""
    ref = scio.read_dump(reference_file("2cs", "out000.sph"))
    b = build(tmp_path, "2cs", n=8000, **COROT)
    assert (b.n, b.nleft) == (ref.n, ref.nleft) == (7860, 3930)
    # the bound covers the CMADJ shift of the first step (<= 2.7e-6, log.txt) and float32
    np.testing.assert_allclose(b.pos, _initial_positions(reference_file("2cs", "out000.sph")),
                               atol=1e-5)
    # masses: the original's float32 sum renormalises 3e-6 differently; a particle whose r/R
    # sits within float32 rounding of a density-table point may take the neighbouring entry
    rel = np.abs(b.m / np.asarray(ref.am, float) - 1.0)
    assert np.count_nonzero(rel > 1e-5) <= 4 and rel.max() < 1e-3


# Validation V32, V33, V34 (README)
@pytest.mark.parametrize("name,omega2_orig,drift_orig,drift_max_orig",
                         [("2cs", 0.0758169, 4.8e-5, 8.5e-5), ("2cr", 0.0758956, 2.8e-5, 3.9e-5)])
def test_corotating_relaxation_and_dynamics(request, name: str, omega2_orig: float,
                                            drift_orig: float, drift_max_orig: float) -> None:
    """Omega^2 at the end of relaxation: the original's value (2cr: 0.0759) and the Keplerian
    M/a^3 with the quadrupole (tidal) correction; the dynamical phase conserves energy at least
    as well as the original, and the orbit stays circular (biout.sph)."""
    d, log = request.getfixturevalue(f"run_{name}")
    omega2 = last_omega2_before_switch(log)
    assert omega2 == pytest.approx(omega2_orig, rel=2e-3)
    relaxed = scio.read_dump(d / "out004.sph")           # t = 2.00: the last relaxed iteration
    assert float(relaxed.t) == pytest.approx(2.0, abs=0.05) and int(relaxed.nrelax) == 2
    pos, _, _, m = dump_arrays(relaxed)
    a, kep, tidal = tidal_omega2(pos, m, int(relaxed.nleft))
    assert a == pytest.approx(3.0, abs=1e-5)              # CMADJ holds the separation at SEP0
    assert omega2 == pytest.approx(tidal, rel=1e-2)       # measured: 0.4 % (2cr)
    assert abs(omega2 - tidal) < 0.3 * abs(omega2 - kep)  # the tides explain most of it
    e = scio.read_energy(d / "energy.sph")
    drift, drift_max = dynamical_drift(e, 2.0)
    assert e["t"][-1] == pytest.approx(4.0)
    assert abs(drift) <= drift_orig                       # measured: 2.3e-5 (2cs), 1.1e-5 (2cr)
    assert drift_max <= 1.25 * drift_max_orig
    b = scio.read_biout(d / "biout.sph")                  # written only while NRELAX = 0
    assert b["t"][0] > 2.0
    assert np.all(np.abs(np.asarray(b["r12"]) / 3.0 - 1.0) < 0.015)


# Validation V35 (README)
def test_2cr_corotating_then_rigid_rotation(run_2cr) -> None:
    """§8.7: after TRELOFF the stars move with v = Omega x r (vorticity 2 Omega), and the whole
    binary orbits at Omega (the orbital phase in biout.sph grows as Omega t)."""
    d, log = run_2cr
    omega = np.sqrt(last_omega2_before_switch(log))
    dump = scio.read_dump(d / "out005.sph")                 # t = 2.5, dynamical
    assert int(dump.nrelax) == 0
    pos, vel, _, m = dump_arrays(dump)
    for sl in (slice(0, dump.nleft), slice(dump.nleft, dump.n)):
        c, vc, g = velocity_gradient(pos[sl], vel[sl], m[sl])
        assert g[0, 1] - g[1, 0] == pytest.approx(2 * omega, rel=0.03)
        np.testing.assert_allclose(vc[:2], omega * np.array([-c[1], c[0]]), atol=0.02 * omega)
    b = scio.read_biout(d / "biout.sph")
    phase = np.unwrap(np.asarray(b["alpha"]))
    rate = np.polyfit(np.asarray(b["t"]), phase, 1)[0]
    assert rate == pytest.approx(omega, rel=0.02)


def test_enout_com_and_spin_for_two_stars(run_2cs) -> None:
    """com.sph and spin.sph (§10.2) of a dynamical iteration against the dump of that iteration:
    per-star COM, COM velocity (synchronised: VX - DT/2 VXDOT) and the spin about the own COM
    from the unsynchronised VX (B19)."""
    d, _ = run_2cs
    dump = scio.read_dump(d / "out006.sph")
    com, spin, en = (scio.read_com(d / "com.sph"), scio.read_spin(d / "spin.sph"),
                     scio.read_energy(d / "energy.sph"))
    k = int(np.argmin(np.abs(np.asarray(en["t"]) - float(dump.t))))
    assert np.asarray(en["t"])[k] == pytest.approx(float(dump.t), rel=1e-6)
    dt = float(en["t"][k] - en["t"][k - 1])
    pos, vel, acc, m = dump_arrays(dump)
    crow = np.array([com[c][k] for c in com.dtype.names])
    srow = np.array([spin[c][k] for c in spin.dtype.names])
    for s, sl in enumerate((slice(0, dump.nleft), slice(dump.nleft, dump.n))):
        ms = m[sl].sum()
        c = (m[sl, None] * pos[sl]).sum(axis=0) / ms
        v = (m[sl, None] * (vel[sl] - 0.5 * dt * acc[sl])).sum(axis=0) / ms
        np.testing.assert_allclose(crow[1 + 6 * s: 4 + 6 * s], c, atol=2e-6)
        np.testing.assert_allclose(crow[4 + 6 * s: 7 + 6 * s], v, atol=2e-6)
        r, u = pos[sl] - c, vel[sl] - v
        j = (m[sl, None] * np.cross(r, u)).sum(axis=0)
        jm = j @ np.array([1, -1, 0]) / np.sqrt(2)
        jp = -j @ np.array([1, 1, 0]) / np.sqrt(2)
        got = srow[1 + 5 * s: 6 + 5 * s]
        np.testing.assert_allclose(got, [*j, jp, jm], atol=2e-5 * np.abs(j).max())


# ------------------------------------------------------------------------------------------
# Irrotational binaries (2i1, 2iq)
# ------------------------------------------------------------------------------------------


# Validation V36 (README)
@pytest.mark.parametrize("iname", ["2i1", "2iq"])
def test_irrotational_binary(tmp_path: Path, iname: str) -> None:
    """§9.9: each star moves with the orbital velocity Omega z x C plus the Riemann-S flow
    Omega lambda (y, x0), lambda = (a1^2-a2^2)/(a1^2+a2^2): irrotational in the inertial frame
    (vorticity << the corotating 2 Omega), and it stays so for a few steps."""
    src = INPUTS / iname
    d = tmp_path / iname
    shutil.copytree(src, d)
    text = (d / "sph.input").read_text()
    text = re.sub(r"TF= [0-9.]+", "TF= 0.25", text)
    (d / "sph.input").write_text(re.sub(r"DTOUT= [0-9.]+", "DTOUT= 0.08", text))
    proc = run_exe(d, nranks=2)
    _check(proc)
    omega = float(re.search(rf"{iname}: Omega=\s*(\S+)", proc.stdout).group(1))
    assert 0.2 < omega < 0.35
    axes2 = "axes2.sph" if iname == "2iq" else "axes1.sph"
    axes = [np.loadtxt(d / "axes1.sph"), np.loadtxt(d / axes2)]
    dumps = sorted(d.glob("out*.sph"))
    assert len(dumps) >= 3
    for k, path in enumerate(dumps):
        dump = scio.read_dump(path)
        assert int(dump.nrelax) == 0
        pos, vel, _, m = dump_arrays(dump)
        for s, sl in enumerate((slice(0, dump.nleft), slice(dump.nleft, dump.n))):
            c, vc, g = velocity_gradient(pos[sl], vel[sl], m[sl])
            assert abs(g[0, 1] - g[1, 0]) < 1e-3 * 2 * omega
            if k == 0:
                a1, a2 = axes[s][0], axes[s][1]
                lam = (a1**2 - a2**2) / (a1**2 + a2**2)
                assert g[0, 1] == pytest.approx(lam * omega, rel=0.02)
                assert g[1, 0] == pytest.approx(lam * omega, rel=0.02)
                assert vc[1] == pytest.approx(omega * c[0], rel=1e-3)
    # 2i1 keeps the original's star 1 at +x (B27): the orbital angle of C2 - C1 in biout.sph
    # (atan2, B20) starts at pi for 2i1 and at 0 for 2iq
    first = scio.read_dump(dumps[0])
    x1 = np.average(np.asarray(first.x[: first.nleft]), weights=np.asarray(first.am[: first.nleft]))
    assert (x1 > 0) == (iname == "2i1")
    alpha0 = float(scio.read_biout(d / "biout.sph")["alpha"][0])
    assert abs(alpha0) == pytest.approx(np.pi if iname == "2i1" else 0.0, abs=0.05)


# ------------------------------------------------------------------------------------------
# Hyperbolic encounters (hy1, hyq)
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def run_hy1(tmp_path_factory) -> Path:
    """The reference hy1_ngr2 inputs and pos.sph (2 x 7803 particles, NAV=2, NGR=2), up to
    t = 1.2, before contact."""
    d = tmp_path_factory.mktemp("hy1")
    for f in ("sph.input", "sph.init", "pos.sph"):
        shutil.copy(reference_file("hy1_ngr2", f), d / f)
    text = (d / "sph.input").read_text()
    (d / "sph.input").write_text(re.sub(r"TF= [0-9.]+", "TF= 1.2", text))
    _check(run_exe(d, nranks=2))
    return d


@pytest.fixture(scope="module")
def run_hyq(tmp_path_factory) -> Path:
    """inputs/hyq (pos.sph + the half-mass pos2.sph) up to t = 1.2."""
    d = tmp_path_factory.mktemp("hyq") / "hyq"
    shutil.copytree(INPUTS / "hyq", d)
    text = (d / "sph.input").read_text()
    (d / "sph.input").write_text(re.sub(r"TF= [0-9.]+", "TF= 1.2", text))
    _check(run_exe(d, nranks=2))
    return d


# Validation V37, V38, V39 (README)
@pytest.mark.parametrize("name", ["hy1", "hyq"])
def test_hyperbolic_orbit_before_contact(request, name: str) -> None:
    """The centre-of-mass separation follows the Kepler hyperbola of RP = 0.5, v_inf = 0.3 while
    the stars are apart (r > 2.2), and the orbit's energy, angular momentum and periastron are
    those of §9.10."""
    d = request.getfixturevalue(f"run_{name}")
    dump = scio.read_dump(d / "out000.sph")
    m = np.asarray(dump.am, float)
    m1, m2 = m[: dump.nleft].sum(), m[dump.nleft:].sum()
    mt, mu = m1 + m2, m1 * m2 / (m1 + m2)
    com = scio.read_com(d / "com.sph")
    c = np.column_stack([com[k] for k in com.dtype.names])
    t = c[:, 0]
    dr, dv = c[:, 1:4] - c[:, 7:10], c[:, 4:7] - c[:, 10:13]
    r = np.linalg.norm(dr, axis=1)
    apart = r > 2.2
    assert apart.sum() > 20 and t[apart][-1] > 1.0
    rk = kepler_separation(t, mt, 0.5, 0.3, 3.5)
    assert np.max(np.abs(r - rk)[apart]) < 2e-3         # measured: 3.3e-4 (hy1), 1.9e-4 (hyq)
    en, ell, rperi = orbit_elements(dr, dv, m1, m2)
    # the point-mass orbital energy holds while the tides are weak (r > 2.9: measured 1e-3);
    # closer in the tidal coupling makes the stars more bound than point masses (+5 % at 2.2)
    far = r > 2.9
    assert far.sum() > 10
    assert np.allclose(en[far], 0.5 * mu * 0.09, rtol=3e-3)
    assert np.allclose(ell[apart], mu * impact_parameter(mt, 0.5, 0.3) * 0.3, rtol=1e-3)
    assert np.allclose(rperi[apart], 0.5, rtol=3e-3)
    # a one-parameter fit of the periastron to r(t)
    grid = np.linspace(0.4, 0.6, 401)
    cost = [np.sum((kepler_separation(t[apart], mt, g, 0.3, 3.5) - r[apart]) ** 2) for g in grid]
    assert grid[int(np.argmin(cost))] == pytest.approx(0.5, abs=2e-3)
    if name == "hy1":
        ref = scio.read_com(reference_file("hy1_ngr2", "com.sph"))
        rc = np.column_stack([ref[k] for k in ref.dtype.names])
        rr = np.linalg.norm(rc[:, 1:4] - rc[:, 7:10], axis=1)
        early = rc[:, 0] < 1.2
        assert np.max(np.abs(r[apart] - np.interp(t[apart], rc[early, 0], rr[early]))) < 1e-3


def test_biout_against_dump(run_hy1) -> None:
    """biout.sph (§10.3) of the first iteration from the dump of that iteration: separation,
    orbital angle atan2 (pi/4 on the diagonal), the largest radius of each star and the
    bulge-axis angles (B20: folded into (-pi/2, pi/2], BU2 with the original's minus sign)."""
    d = run_hy1
    dump = scio.read_dump(d / "out000.sph")
    b = scio.read_biout(d / "biout.sph")
    row = np.array([b[k][0] for k in b.dtype.names])
    assert row[0] == pytest.approx(float(dump.t), rel=1e-5)
    pos, _, _, m = dump_arrays(dump)
    cs, rmax, bu = [], [], []
    for sl in (slice(0, dump.nleft), slice(dump.nleft, dump.n)):
        c = (m[sl, None] * pos[sl]).sum(axis=0) / m[sl].sum()
        dist = np.linalg.norm(pos[sl] - c, axis=1)
        far = pos[sl][np.argmax(dist)] - c
        cs.append(c)
        rmax.append(dist.max())
        bu.append(np.arctan(far[1] / far[0]))
    d12 = cs[1] - cs[0]
    np.testing.assert_allclose(row[1:], [np.linalg.norm(d12), np.arctan2(d12[1], d12[0]),
                                         rmax[0], rmax[1], bu[0], -bu[1]], rtol=2e-5, atol=2e-5)
    assert row[2] == pytest.approx(np.pi / 4, abs=1e-4)
    # the original's first line for the same run (t = 0.0336)
    ref = scio.read_biout(reference_file("hy1_ngr2", "biout.sph"))
    np.testing.assert_allclose(row[1:5], [ref[k][0] for k in ref.dtype.names[1:5]], rtol=1e-4)


def test_biout_single_star_has_no_star2_columns(tmp_path: Path) -> None:
    """B20: a single star writes zeros for star 2 (the original wrote NaN)."""
    write_input(tmp_path / "sph.input", n=1000, tf=0.4, nrelax=0, dtout=0.0)
    write_init(tmp_path / "sph.init", "1es")
    _check(run_exe(tmp_path, nranks=1))
    b = scio.read_biout(tmp_path / "biout.sph")
    assert len(b) >= 2
    for k in ("r12", "alpha", "rmax2", "bu2"):
        np.testing.assert_array_equal(b[k], 0.0)
    assert np.all((np.asarray(b["rmax1"]) > 0.8) & (np.asarray(b["rmax1"]) < 1.01))


def test_nrelax2_needs_two_stars(tmp_path: Path) -> None:
    """NRELAX = 2 (the corotating-binary relaxation) with one star: refused by the input rules
    (a setup rule of the table; the corpus case setup_1es_nrelax_2 runs both entry points).
    RELAX and CMADJ keep their own guard (abort_run: 'NRELAX=2 needs a binary') for callers of
    the core that bypass the input checks."""
    write_input(tmp_path / "sph.input", n=1000, tf=0.1, nrelax=2)
    write_init(tmp_path / "sph.init", "1es")
    proc = run_exe(tmp_path, nranks=1)
    assert proc.returncode == 2
    assert "sph.input: NRELAX=2 not one of 0,1 for INAME '1es'" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sph.init", "sph.input"]


# ------------------------------------------------------------------------------------------
# Gravity: particles off the grid (§6.6) and the box modes (§6.1)
# ------------------------------------------------------------------------------------------


def test_off_grid_particles_feel_the_monopole(tmp_path: Path) -> None:
    """A 2cs binary in a box too flat for it (|z| < 0.45): the particles off the mesh get the
    monopole -M_in/|r - R_in| of the mesh particles, and every QGRAV call reports NPOUT with a
    warning when NPOUT > N/5."""
    box = dict(BOX, zgrmin=-0.45, zgrmax=0.45)
    write_input(tmp_path / "sph.input", n=2000, tf=0.05, dtout=0.01, nrelax=2, sep0=3.0,
                treloff=10.0, **box)
    write_init(tmp_path / "sph.init", "2cs")
    proc = run_exe(tmp_path, nranks=2)
    _check(proc)
    counts = [int(v) for v in re.findall(r"QGRAV: NPOUT=\s*(\d+)", proc.stdout)]
    warnings = proc.stdout.count("NPOUT.GT.N/5")
    assert counts and warnings == len(counts)
    dump = scio.read_dump(tmp_path / "out000.sph")
    assert min(counts) > dump.n / 5
    pos, _, _, m = dump_arrays(dump)
    ngrav = 64
    lo, hi = np.array([-2.7, -2.7, -0.45]), np.array([2.7, 2.7, 0.45])
    h = (hi - lo) / (ngrav - 2.2)
    xi = (pos - (lo - 1.1 * h)) / h + 1.0                   # §6.2 grid coordinate
    inside = np.all((xi >= 1.0) & (xi < ngrav), axis=1)
    clear = np.all(np.minimum(np.abs(xi - 1.0), np.abs(xi - ngrav)) > 1e-3, axis=1)
    # the dump's iteration: its QGRAV count is the one printed before its OUTPUT block
    head = proc.stdout.split("OUTPUT: end of iteration    1")[0]
    assert int(re.findall(r"QGRAV: NPOUT=\s*(\d+)", head)[-1]) == np.count_nonzero(~inside)
    m_in = m[inside].sum()
    r_in = (m[inside, None] * pos[inside]).sum(axis=0) / m_in
    out = ~inside & clear
    dist = np.linalg.norm(pos[out] - r_in, axis=1)
    np.testing.assert_allclose(np.asarray(dump.grpot, float)[out], -m_in / dist, rtol=2e-5)


NAMX = 2000


def _mass_cut(c: np.ndarray, m: np.ndarray, mtot: float, pm: float, lim: float,
              lo: float, hi: float) -> tuple[float, float]:
    """§6.1 step 4 for one flagged dimension, written out from the spec."""
    width = hi - lo
    ib = np.minimum((((c - lo) * NAMX / width).astype(int)) + 1, NAMX)
    hist = np.bincount(ib, weights=m, minlength=NAMX + 1)[1:]
    left = np.cumsum(hist) / mtot
    right = np.cumsum(hist[::-1]) / mtot
    bl = int(np.argmax(left > pm)) + 1 if np.any(left > pm) else NAMX + 1
    br = NAMX - int(np.argmax(right > pm)) if np.any(right > pm) else 0
    newlo = lo + (bl - 1) * width / NAMX
    newhi = lo + br * width / NAMX
    if hi > lim:
        hi = newhi if newhi > lim else lim
    if lo < -lim:
        lo = newlo if newlo < -lim else -lim
    return lo, hi


def _expected_box(pos: np.ndarray, m: np.ndarray, ngr: int, lim: np.ndarray, t: float):
    """§6.1 box selection for NGR > 1, from the spec text; returns (ngr after, box(6))."""
    box = np.column_stack([pos.min(axis=0), pos.max(axis=0)])
    to_fixed = ngr == 21 and t > 5.0
    if to_fixed:
        box = np.column_stack([-lim, lim])
    crossed = np.zeros(3, bool)
    if ngr > 89:
        crossed = (box[:, 1] > lim) | (box[:, 0] < -lim)
        if crossed.any() and 200 < ngr < 300:
            ngr -= 200
    if 90 <= ngr <= 99 or ngr == 398:
        pm = 0.5 * (1.0 - (ngr % 100) / 100.0)
        for k in np.flatnonzero(crossed):
            box[k] = _mass_cut(pos[:, k], m, m.sum(), pm, lim[k], box[k, 0], box[k, 1])
    if ngr == 398:
        box = np.column_stack([np.maximum(box[:, 0], -2 * lim), np.minimum(box[:, 1], 2 * lim)])
    return (1 if to_fixed else ngr), box.ravel()


@pytest.mark.parametrize("ngr,lim,t", [
    (2, (1.0, 1.0, 1.0), 0.0), (21, (1.0, 1.0, 1.0), 4.0), (21, (1.5, 1.2, 1.0), 6.0),
    (90, (1.0, 9.0, 9.0), 0.0), (95, (9.0, 0.6, 9.0), 0.0), (99, (0.8, 0.8, 0.5), 0.0),
    (95, (9.0, 9.0, 9.0), 0.0), (290, (0.7, 9.0, 0.9), 0.0), (295, (9.0, 9.0, 9.0), 0.0),
    (398, (0.5, 0.5, 0.5), 0.0), (398, (9.0, 0.3, 9.0), 0.0), (350, (0.5, 0.5, 0.5), 0.0)])
def test_gravity_box_modes(ngr: int, lim: tuple, t: float) -> None:
    """The box of NGR = 21, 90-99, 290-299, 398 (and another > 1, like 2) is the spec's, and the
    particles outside it are counted in NPOUT."""
    rng = np.random.default_rng(ngr + int(10 * t))
    pos = np.concatenate([rng.normal(0.0, 0.5, size=(3000, 3)), rng.normal(0.0, 2.0, size=(60, 3))])
    pos = pos * np.array([1.0, 0.8, 0.6])
    m = rng.uniform(0.5, 1.5, size=len(pos))
    m /= m.sum()
    limv = np.array(lim, float)
    comm, _, _ = core().sc_gravity_comm_world()
    box_in = np.r_[-3.0, 3.0, -3.0, 3.0, -3.0, 3.0, limv]
    ngr_out, box_out, gx, gy, gz, grpot, npout = core().sc_qgrav(
        comm, 16, pos[:, 0].copy(), pos[:, 1].copy(), pos[:, 2].copy(), m, ngr, box_in.copy(),
        t, 0)
    ngr_exp, box_exp = _expected_box(pos, m, ngr, limv, t)
    assert ngr_out == ngr_exp
    np.testing.assert_allclose(box_out[:6], box_exp, rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(box_out[6:], limv)
    h = (box_exp[1::2] - box_exp[0::2]) / (16 - 2.2)
    xi = (pos - (box_exp[0::2] - 1.1 * h)) / h + 1.0
    assert npout == np.count_nonzero(~np.all((xi >= 1.0) & (xi < 16), axis=1))
    assert np.all(np.isfinite(grpot)) and np.all(grpot < 0)
